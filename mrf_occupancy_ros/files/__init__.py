"""Files the mapper reads and writes: params (the parameter table and ROS 2 params files),
state (the mapper's state file), map_io (map_server's PGM + YAML) and figures (maps drawn
with matplotlib, imported only when a figure is drawn).
"""
