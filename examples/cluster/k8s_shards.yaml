# A Kirchhoff study as a Kubernetes Indexed Job: completion index i computes shard i+1 of N
# (`--shard auto/N` reads JOB_COMPLETION_INDEX). Every pod writes to a shared volume:
#   kubectl apply -f k8s_shards.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/kirchhoff-shards
#   kubectl apply -f k8s_merge.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: kirchhoff-shards
spec:
  completionMode: Indexed
  completions: 8        # N: keep equal to the `auto/8` below
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: kirchhoff:latest   # an image with the `kirchhoff` binary and the checkout at /kirchhoff
          workingDir: /kirchhoff
          command: ["sh", "-c"]
          args:
            - kirchhoff run systems/ev_heat_pump/experiments/paper_sweep.toml
              --shard auto/8 --threads 4 --out /results/shard-$JOB_COMPLETION_INDEX
          resources:
            requests: { cpu: "4", memory: 2Gi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: kirchhoff-results }
