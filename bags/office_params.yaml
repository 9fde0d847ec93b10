# mrf_replay parameters for the bundled office bag: 0.05 m cells (the world's), the paper's
# sensor model and kernel. These are the defaults, written out.
/**:
  ros__parameters:
    resolution: 0.05
    p_hit: 0.9
    p_miss: 0.1
    kernel_mode: paper
    kernel_size: 3
    sigma2: 0.25
