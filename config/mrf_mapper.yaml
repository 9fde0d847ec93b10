# Parameters of the mrf_mapper node (ROS 2 params file), all of them at their defaults.
#   ros2 run mrf_occupancy_ros mrf_mapper --ros-args --params-file config/mrf_mapper.yaml
# Units: metres, seconds, radians. [start] = read-only: only a params file or launch sets it.
/**:
  ros__parameters:
    # Frames and inputs.
    map_frame: map                             # [start] Frame of the maps and of the incoming poses.
    pose_source: topic                         # [start] Scans placed by: topic (pose topic + laser_x/y/yaw)
                                               # or tf (/tf and /tf_static: map_frame to each scan's frame).
    pose_type: geometry_msgs/msg/PoseStamped   # [start] Pose topic type: geometry_msgs/msg/PoseStamped,
                                               # geometry_msgs/msg/PoseWithCovarianceStamped or nav_msgs/msg/Odometry.
    laser_x: 0.0                               # Laser position on the robot base, forward (m).
    laser_y: 0.0                               # Laser position on the robot base, left (m).
    laser_yaw: 0.0                             # Laser heading on the robot base (rad).
    # Time synchronisation of scans with poses.
    pose_tolerance: 0.1                        # Largest scan-to-pose stamp gap accepted (s).
    max_scan_wait: 0.5                         # How long a scan waits for a newer pose (s; longer while poses sit unread).
    max_waiting_scans: 100                     # [start] Scans that may wait for poses at once.
    pose_buffer_span: 30.0                     # [start] Seconds of poses kept for matching.
    # Map and sensor model.
    resolution: 0.05                           # [start] Cell size (m).
    max_cells: 100000000                       # [start] Hard cap on cells of the map.
    p_hit: 0.9                                 # [start] Occupancy probability of a beam's end cell.
    p_miss: 0.1                                # [start] Occupancy probability of a cell a beam passes.
    clear_on_no_return: false                  # [start] Beams with no return clear free space.
    no_return_range: 0.0                       # [start] Clearing distance of no-return beams (m), 0 = range_max.
    max_range: 0.0                             # [start] Beams are cut (no end point) beyond this (m), 0 = no cut.
    clamp: false                               # [start] Clamp raw log-odds to [clamp_min, clamp_max].
    clamp_min: -2.0                            # [start] Lower log-odds clamp (OctoMap: -2).
    clamp_max: 3.5                             # [start] Upper log-odds clamp (OctoMap: 3.5).
    change_scans: 0                            # A cell whose last N observations all contradicted the map
                                               # forgets its past (a changing world; README), 0 = never.
    # MRF filter: a live change recomputes the filtered map from the raw one at once.
    kernel_mode: paper                         # paper (n_v x n_v window) or exact (truncated MAP filter).
    kernel_size: 3                             # n_v of the paper kernel (odd, 3..31).
    sigma2: 0.25                               # sigma^2 of the MRF likelihood (larger = smoother).
    exact_eps: 0.001                           # Mass the exact kernel may drop at its window edge.
    filter_mode: linear                        # What map shows: linear (the paper's v_n (*) L), gated
                                               # (linear, but raw obstacles hit twice or in a line are kept)
                                               # or edge (only structures occupied; free space smoothed
                                               # with free space; for planners, docs/filtering.md).
    # Output.
    output_mode: trinary                       # OccupancyGrid values: trinary (0/100/-1) or scale (0..100/-1).
    occupied_thresh: 0.65                      # Probability above which a cell is occupied.
    free_thresh: 0.25                          # Probability below which a cell is free.
    publish_period: 1.0                        # Seconds between map publications (only when changed).
    diagnostics_period: 1.0                    # [start] Seconds between /diagnostics messages.
    # Files.
    map_save_dir: mrf_maps                     # Folder ~/save_map writes into (nothing is written outside it).
    save_on_shutdown: false                    # Save both maps on SIGINT / SIGTERM.
    # Mapper state (raw and filtered log-odds): loaded at start, saved atomically on ~/save_map,
    # every autosave_period and at shutdown, so a restarted node continues the same map.
    state_path: ""                             # [start] State file, '' = off; relative = to the working
                                               # directory at start; no '..'. Only its folder is written.
    autosave_period: 0.0                       # [start] Seconds between saves of a changed state, 0 = off.
    on_bad_state: refuse                       # [start] Unusable state file (truncated, damaged, foreign,
                                               # other parameters): refuse (exit 2) or start_fresh
                                               # (the file is renamed <name>.bad-<time>, the map starts empty).
    # Live view.
    foxglove_port: 0                           # [start] WebSocket port of the Foxglove live view
                                               # (Foxglove: Open connection, ws://host:PORT), 0 = off.
