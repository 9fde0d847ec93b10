# mrf_replay parameters for the bundled corridor bag: the paper's experiment (Fig. 4 and 5),
# at 0.1 m cells so that the sensor's 9-cell range is 0.9 m. Everything else is the default.
/**:
  ros__parameters:
    resolution: 0.1
    p_hit: 0.9
    p_miss: 0.1
    kernel_mode: paper
    kernel_size: 3
    sigma2: 0.25
