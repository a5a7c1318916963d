# Joins the shards written by deploy/k8s/collect-job.yaml into /data/dm, then validates it.
# Apply once that job is complete (see its header).
apiVersion: batch/v1
kind: Job
metadata:
  name: planguard-dm-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: planguard:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              OUT=/data/dm;
              planguard data merge --shards $OUT-shard-* --out $OUT &&
              planguard data validate $OUT
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: planguard-data}
