# Merges the shards of k8s_shards.yaml once that Job has completed (a merge of unfinished
# shards refuses with experiment::E107 and names the missing ones).
apiVersion: batch/v1
kind: Job
metadata:
  name: kirchhoff-merge
spec:
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: kirchhoff:latest
          workingDir: /kirchhoff
          command: ["sh", "-c"]
          args:
            - kirchhoff merge /results/shard-* --threads 4 --out /results/merged
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: kirchhoff-results }
