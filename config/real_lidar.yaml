# Parameters for real 2-D lidars (SICK / Hokuyo class), chosen by measurement on the four
# CARMEN logs of ../shared/datasets (see README, "Real laser logs"): the share of scan end
# points that land on cells the map calls occupied rises from 0.32-0.57 with the paper's
# p = 0.9 / 0.1 to 0.71-0.87 with p_hit 0.7 / p_miss 0.45, because weak free evidence no
# longer erodes walls that grazing beams cross. p_hit, p_miss and max_range differ from the
# defaults; the rest are the defaults, written out because the results depend on them.
#   mrf_replay BAG --params config/real_lidar.yaml
/**:
  ros__parameters:
    resolution: 0.05          # m; Nav2's usual map resolution
    p_hit: 0.7                # OctoMap's hit probability
    p_miss: 0.45              # weaker than OctoMap's 0.4: grazing beams cross thin walls
    max_range: 30.0           # m; 97 % of real returns are closer, and 0.5 deg of heading
                              # error is already 0.26 m there
    clear_on_no_return: false # no-return beams carry no end point: do not clear along them
    clamp: false              # keeps replays of several bags additive (--jobs)
    kernel_mode: paper
    kernel_size: 3
    sigma2: 0.25
