"""Kirchhoff: equation-based acausal modelling (TOML systems compiled to stiff DAEs)."""

import os
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

__version__: str
#: Version of the saved compiled-model format that `Model.save` writes and `load` reads.
FORMAT_VERSION: int

_Path = str | os.PathLike[str]
_Floats = Sequence[float] | npt.NDArray[np.float64]

class KirchhoffError(Exception):
    """A diagnostic or simulation error; str() is the rendered report."""

    #: Stable code of the (first) error, e.g. "model::E012", "sim::E004", "param::E001".
    code: str | None
    #: Every code carried (a model can have several diagnostics).
    codes: tuple[str, ...]
    #: Location of a model diagnostic (1-based line and column), else None.
    file: str | None
    line: int | None
    column: int | None

class Params:
    """A full parameter vector with names; dependent parameters follow changes."""

    @property
    def names(self) -> list[str]: ...
    def get(self, name: str) -> float: ...
    def set(self, name: str, value: float) -> None: ...
    def set_table(self, name: str, x: _Floats, values: _Floats) -> None:
        """Replaces a table's breakpoints and values (sizes as compiled; for a
        2-D table `x` is both breakpoint vectors concatenated)."""
    def table_x(self, name: str) -> npt.NDArray[np.float64]: ...
    def to_dict(self) -> dict[str, float]: ...
    def copy(self) -> Params: ...
    def __getitem__(self, name: str) -> float: ...
    def __setitem__(self, name: str, value: float) -> None: ...
    def __contains__(self, name: str) -> bool: ...
    def __len__(self) -> int: ...

class State:
    """A point to start or continue a simulation from."""

    def __init__(self, t: float, y: _Floats, d: _Floats, initial: bool = False) -> None: ...
    @property
    def t(self) -> float: ...
    @property
    def y(self) -> npt.NDArray[np.float64]: ...
    @property
    def d(self) -> npt.NDArray[np.float64]: ...
    @property
    def initial(self) -> bool: ...

class Result:
    """Recorded results of one run, by column (read-only numpy arrays)."""

    @property
    def t(self) -> npt.NDArray[np.float64]: ...
    @property
    def names(self) -> list[str]: ...
    @property
    def units(self) -> dict[str, str]: ...
    @property
    def final_state(self) -> State: ...
    @property
    def stats(self) -> dict[str, float]: ...
    def __getitem__(self, name: str) -> npt.NDArray[np.float64]: ...
    def __contains__(self, name: str) -> bool: ...
    def __len__(self) -> int: ...
    def to_dict(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def to_pandas(self) -> Any:
        """A pandas.DataFrame indexed by time; needs pandas installed."""

class Model:
    """A compiled model; parameter changes never recompile it."""

    @property
    def name(self) -> str: ...
    @property
    def outputs(self) -> list[str]: ...
    @property
    def unknowns(self) -> list[str]: ...
    def unit(self, name: str) -> str: ...
    def params(self) -> Params: ...
    def initial_state(self, start: float = 0.0, params: Params | None = None) -> State: ...
    def simulate(
        self,
        t_end: float,
        start: float = 0.0,
        interval: float | None = None,
        vars: Sequence[str] | None = None,
        rtol: float | None = None,
        params: Params | None = None,
        *,
        start_state: State | None = None,
        method: str | None = None,
        atol_scale: float | None = None,
        max_steps: int | None = None,
    ) -> Result:
        """Simulates to `t_end` from `start` (or from `start_state`, whose time
        is then the start). `interval=None` records every accepted step;
        `method` is "bdf" (default) or "esdirk34"; `max_steps` is the step
        budget (100 000 by default; more raises sim::E003). The GIL is released."""
    def save(self, path: _Path, *, binary: bool = False) -> None: ...
    def to_bytes(self, *, binary: bool = True) -> bytes: ...

def compile(source: _Path, *, base: _Path | None = None) -> Model:
    """Compiles a system file, or a system given as text (a multi-line str);
    `uses` paths of a text resolve against `base` (default: the current directory)."""

def load(path: _Path) -> Model:
    """Loads a model saved with `Model.save` (JSON or binary)."""

def load_bytes(data: bytes) -> Model: ...
def run_experiment(
    path: _Path,
    out: _Path,
    *,
    threads: int | None = None,
    rtol: float | None = None,
    method: str | None = None,
) -> dict[str, Any]:
    """Runs an experiment file like `kirchhoff run`; writes results to `out` and
    returns {"name", "out", "runs" (KPIs per run), "dp_solutions", "wall_s"}."""
