# A large D_M as a Kubernetes Indexed Job: pod K of N (JOB_COMPLETION_INDEX) collects shard K/N
# of one collection onto a shared volume; deploy/k8s/merge-job.yaml joins them afterwards.
#
#   kubectl apply -f deploy/k8s/collect-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/planguard-dm
#   kubectl apply -f deploy/k8s/merge-job.yaml
#
# The image needs `planguard` on PATH and a shell (deploy/Dockerfile builds one). N is
# `completions` below and must match the `N=` in the command. A failed pod is retried
# (backoffLimitPerIndex) and resumes its shard: only the missing episodes are simulated.
# crates/cli/tests/deploy.rs runs this file's command locally for every index.
apiVersion: batch/v1
kind: Job
metadata:
  name: planguard-dm
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: collect
          image: planguard:latest
          resources:
            requests: {cpu: "4", memory: 4Gi}
            limits: {cpu: "4", memory: 4Gi}
          command: ["/bin/sh", "-c"]
          args:
            - >-
              N=16 EPISODES=10000 SEED=0 OUT=/data/dm;
              exec planguard collect --scenario assets/scenarios/random.toml
              --task assets/tasks/pick_place.toml --episodes $EPISODES --seed $SEED
              --shard $JOB_COMPLETION_INDEX/$N --jobs 4 --out $OUT-shard-$JOB_COMPLETION_INDEX
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: planguard-data}
