# Composite a manifest with a Kubernetes Indexed Job, one shard per completion index:
#
#   kubectl apply -f tools/k8s/epbr-job.yaml
#
# Each pod runs `epbr composite --manifest … --shard auto --skip-existing`: its shard is
# JOB_COMPLETION_INDEX (set by the Job controller) of EPBR_SHARD_COUNT, which must equal
# `completions`. A pod that is retried, or the Job run again, redoes only the missing
# frames. Logs (one JSON line per frame) go to /data/logs/shard-<index>.jsonl.
# Replace the image (one with the epbr binary and a Vulkan driver for the GPU) and the
# claim holding the dataset.
apiVersion: batch/v1
kind: Job
metadata:
  name: epbr-composite
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: epbr
          image: registry.example.com/epbr:latest
          command: ["sh", "-c"]
          args:
            - >-
              mkdir -p /data/logs &&
              exec epbr composite --manifest /data/frames.txt -o /data/out
              --shard auto --skip-existing
              --log /data/logs/shard-$JOB_COMPLETION_INDEX.jsonl
          env:
            - name: EPBR_SHARD_COUNT
              value: "8"
          resources:
            limits:
              # One GPU per pod, one warm process per GPU.
              nvidia.com/gpu: 1
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: epbr-data
