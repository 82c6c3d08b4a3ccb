# A planned region mapped on Kubernetes (docs/survey.md): an Indexed Job whose pods each run
# `dagmap map-crop /region` (dagmap reads the pod's JOB_COMPLETION_INDEX), then a Job that
# merges the crops. Both mount the region folder (the plan, made with the survey mounted at
# /survey so its tile paths resolve in the pods) and the survey read-only.
#
#   kubectl apply -f deploy/k8s/map-region.yaml            # after setting completions below
#   kubectl wait --for=condition=complete --timeout=24h job/dagmap-map-crops
#   kubectl apply -f deploy/k8s/merge.yaml
#
# Set `completions` to the plan's crop count (`grep -c '"index":' plan.json`); a crop already
# done is skipped, so re-applying after a failure maps only what was left.
apiVersion: batch/v1
kind: Job
metadata:
  name: dagmap-map-crops
  labels:
    app.kubernetes.io/name: dagmap
    app.kubernetes.io/component: map-crop
spec:
  completionMode: Indexed
  completions: 14
  parallelism: 8
  backoffLimit: 6
  template:
    metadata:
      labels:
        app.kubernetes.io/name: dagmap
    spec:
      restartPolicy: Never
      containers:
        - name: map-crop
          image: dagmap:0.1.0
          command: ["dagmap", "map-crop", "/region"]
          env:
            # One thread per pod: the cluster's cores go to the crops.
            - name: RAYON_NUM_THREADS
              value: "1"
          resources:
            requests:
              cpu: "1"
              memory: 3Gi
            limits:
              memory: 6Gi
          volumeMounts:
            - name: region
              mountPath: /region
            - name: survey
              mountPath: /survey
              readOnly: true
      volumes:
        - name: region
          persistentVolumeClaim:
            claimName: dagmap-region
        - name: survey
          persistentVolumeClaim:
            claimName: dagmap-survey
            readOnly: true
