# ROS 2 parameters of the node graph for the study unit (ros2 run / ros2 launch on a full ROS
# install: `--ros-args --params-file config/ros/study_params.yaml`). Keyed by node name under
# any namespace (`/**/NAME`: a plain `NAME` matches only in the root namespace);
# `kaplan-fcr launch` hands every node the whole run in `run_spec` instead.
/**:
  ros__parameters:
    run_spec: ''                 # the whole run (RunSpec JSON or a spec file / bag); '' = below
    test: fcr-d-up-ramp          # or fcr-n-step, fcr-n-sine:40, replay:/path/to/bag ...
    load: 0.45                   # pu GV opening
    droop: 0.04                  # pu, the tested product's
    fcr_n_droop: 0.0             # pu, FCR-N beside FCR-D (0 = off)
    endurance: false
    edition: '2025'
    unit_file: ''                # '' = the shipped study unit
    unit_overrides: [none]       # e.g. [waterway.water_time_constant_s=0.8]
    mode: stepped                # stepped | realtime
/**/fcr_injector:
  ros__parameters:
    watchdog_s: 5.0
    start_timeout_s: 30.0
    expected_frequency_subscribers: 3
/**/fcr_evaluator:
  ros__parameters:
    t_fme_s: 1.0
/**/mcap_recorder:
  ros__parameters:
    bag_path: runs/ros_run
