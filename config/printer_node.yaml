# Example parameters of printer_node (printer_node --help lists them all, with units).
#   printer_node --params-file config/printer_node.yaml
#   ros2 run silc_ros printer_node --ros-args --params-file $(ros2 pkg prefix silc_ros)/share/silc_ros/config/printer_node.yaml
printer_node:
  ros__parameters:
    rows: 48                      # px
    cols: 48                      # px
    seed: 3                       # substrate, kernel noise and scan noise
    noise_mode: layer             # layer | droplet | interval
    scan_noise_nm: 0.5            # nm
    max_pulse_us: 4000.0          # µs
    state_dir: ""                 # durable per-job state ('' = none)
    log_level: info               # can change while running
