"""Public laser logs: carmen (reading CARMEN logs) and carmen_import (mrf_import_carmen,
which turns one into a rosbag2).
"""
