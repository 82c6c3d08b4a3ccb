# The merge of a region mapped by deploy/k8s/map-region.yaml: run it once that Job is
# complete. Writes /region/region.geojson (WGS84 for UTM surveys) and /region/region.osm.
apiVersion: batch/v1
kind: Job
metadata:
  name: dagmap-merge
  labels:
    app.kubernetes.io/name: dagmap
    app.kubernetes.io/component: merge
spec:
  completions: 1
  backoffLimit: 2
  template:
    metadata:
      labels:
        app.kubernetes.io/name: dagmap
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: dagmap:0.1.0
          command:
            ["dagmap", "merge", "/region", "-o", "/region/region.geojson", "--lanelet2", "/region/region.osm"]
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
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
