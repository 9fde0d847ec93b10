# Parameters for real 2-D lidars (SICK / Hokuyo class), chosen on held-out beams of the four
# CARMEN logs of ../shared/datasets and the two robot bags of ../shared/rosbags (README,
# "Real laser logs"; `make sensor-model`, docs/real_data/sensor_study.md): every 10th scan
# is kept out of the map and the map is asked about its beams. Of 26 sensor models
# (p_hit 0.6-0.9 x p_miss 0.1-0.45, some clamped), p_hit 0.8 / p_miss 0.3 unclamped gives
# the published map the lowest held-out log-loss (0.0507 at sigma2 0.25, mean of the six; the
# raw map 0.0597, against 0.107 for the former 0.7 / 0.45 chosen by in-sample end points).
# p_hit, p_miss, max_range, sigma2 and filter_mode differ from the defaults; the rest are the
# defaults, written out because the results depend on them.
#   mrf_replay BAG --params config/real_lidar.yaml
/**:
  ros__parameters:
    resolution: 0.05          # m; Nav2's usual map resolution
    p_hit: 0.8                # one hit (+1.39) outweighs 1.6 misses
    p_miss: 0.3               # a miss is -0.85: free space seen twice is confident
    max_range: 30.0           # m; 97 % of real returns are closer, and 0.5 deg of heading
                              # error is already 0.26 m there
    clear_on_no_return: false # no-return beams carry no end point: do not clear along them
    clamp: false              # OctoMap's [-2, 3.5] triples held-out log-loss (free space
                              # never confident); it would also make replays of several bags
                              # non-additive (--jobs)
    kernel_mode: paper
    kernel_size: 3
    sigma2: 1.0               # held-out log-loss of the edge map 0.0500 (0.25: 0.0507, 0.1:
                              # 0.0518; n_v 5 reaches 0.0489 at 2.8 x the taps; filtering.md)
    filter_mode: edge         # only structures occupied, free space smoothed with free space
                              # (docs/filtering.md): beats the raw map on held-out beams
