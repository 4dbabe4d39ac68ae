# Example parameters of controller_node (controller_node --help lists them all, with units).
#   controller_node --params-file config/controller_node.yaml
controller_node:
  ros__parameters:
    rows: 48                      # px, must match the printer
    cols: 48                      # px
    preset: test4                 # Afkhami et al. Table 1: SILC-MPC N=2 P_N=1
    algorithm: ""                 # '' = the preset's law; silc_mpc_constrained for the constrained variant
    increment_nm: 150.0           # nm per layer
    max_scan_abs_nm: 1000000.0    # nm; can change while running
    state_dir: ""
    log_level: info
