# Example parameters of supervisor_node (supervisor_node --help lists them all, with units).
#   supervisor_node --params-file config/supervisor_node.yaml
supervisor_node:
  ros__parameters:
    layers: 25
    rows: 48                      # px, the job's grid
    cols: 48
    layer_timeout_s: 10.0         # s
    max_retries: 3
    pace_s: 0.0                   # s between grants; can change while running (silc-cell ctl pace S)
    managed_nodes: [printer_node, controller_node]
    summary_json: ""
