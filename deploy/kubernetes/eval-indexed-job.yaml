# A sharded `tinydt eval` as a Kubernetes Indexed Job, then the merge as a second Job.
#
#   kubectl apply -f deploy/kubernetes/eval-indexed-job.yaml -l step=shards
#   kubectl wait --for=condition=complete job/tinydt-eval --timeout=2h
#   kubectl apply -f deploy/kubernetes/eval-indexed-job.yaml -l step=merge
#
# (Indexed Jobs need Kubernetes 1.21+, backoffLimitPerIndex 1.28+; drop that line on older.)
#
# Each pod evaluates its share (`--shard auto` reads JOB_COMPLETION_INDEX; `--shard-count`
# must equal `completions`) into /work/parts/part-<index>.json on a shared volume; the merge
# prints exactly what one unsharded `tinydt eval --json` prints, into /work/parts/eval.json.
# Replace the image (one with `tinydt` and the policy file under /work) and the volume claim.
apiVersion: batch/v1
kind: Job
metadata:
  name: tinydt-eval
  labels: {app: tinydt, step: shards}
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    metadata:
      labels: {app: tinydt, step: shards}
    spec:
      restartPolicy: Never
      containers:
        - name: eval
          image: tinydt:latest
          command: ["sh", "-c"]
          args:
            - >-
              mkdir -p /work/parts &&
              tinydt eval --policy /work/models/q4.tdt --episodes 250 --seed 0
              --shard auto --shard-count 8
              --out /work/parts/part-$JOB_COMPLETION_INDEX.json
          resources:
            requests: {cpu: "2", memory: 1Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          persistentVolumeClaim: {claimName: tinydt-work}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: tinydt-eval-merge
  labels: {app: tinydt, step: merge}
spec:
  completions: 1
  template:
    metadata:
      labels: {app: tinydt, step: merge}
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: tinydt:latest
          command: ["sh", "-c"]
          args:
            - >-
              tinydt eval --merge /work/parts/part-*.json --json > /work/parts/eval.json.partial &&
              mv /work/parts/eval.json.partial /work/parts/eval.json &&
              cat /work/parts/eval.json
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          persistentVolumeClaim: {claimName: tinydt-work}
