"""mrf_bench: how fast the mapper is on this machine, beside the C reference mapper and
OctoMap (native), scan workloads (scans), the core (core), the node over DDS (live), Dask
(cluster) and the plots (plot); main is the command.
"""
