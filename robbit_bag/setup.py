"""Install robbit_bag: the library and its one executable, `bag` (robbit-bag, setup.cfg)."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

robbit_setup(
    'robbit_bag',
    'Robbit bags (ROS-free): the rosbag2-convention MCAP writer and reader, robbit-bag.',
)
