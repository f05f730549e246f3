# A Kubernetes Indexed Job over a mirrorball batch: pod i processes shard
# i/N (every N-th capture of the manifest), with the index Kubernetes gives
# it in $JOB_COMPLETION_INDEX. All pods mount the same volume (ReadWriteMany)
# that holds the manifest, the photos and the output folder; shards write
# disjoint folders and their own summaries, so they never write the same file.
#
#   kubectl apply -f docs/batch/k8s-indexed-job.yaml
#   kubectl wait --for=condition=complete job/mirrorball-batch --timeout=6h
#
# A pod whose shard had a failed capture exits with status 1 and Kubernetes
# retries that index (up to backoffLimit, or backoffLimitPerIndex on
# Kubernetes >= 1.28): the retry skips the finished captures and redoes only
# the failures. A capture that fails for good (a broken photo) stays failed;
# read /data/maps/batch_summary.shard-I-of-8.json.
apiVersion: batch/v1
kind: Job
metadata:
  name: mirrorball-batch
spec:
  completionMode: Indexed
  completions: 8        # the shard count: keep it equal to N in --shard below
  parallelism: 8
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: mirrorball
          image: registry.example.com/mirrorball:0.1.0   # an image with the mirrorball binary
          command: ["sh", "-c"]
          args:
            - >-
              exec mirrorball batch /data/captures.jsonl --out /data/maps
              --shard "${JOB_COMPLETION_INDEX}/8" --jobs 2
          # --memory-budget-mb defaults to half of the container's memory
          # limit (read from its cgroup), here 2 GiB for two captures at once.
          resources:
            requests: {cpu: "2", memory: 4Gi}
            limits: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: light-probes
