"""Print `name==version` for every distribution pip installed in this environment.

`pip freeze` is not usable as a lock here: the ROS wheels carry egg-info metadata of their
inner packages (rclpy, std_msgs, ...) that are not installable names on the index. Only
distributions with INSTALLER = pip are real, installable packages.
"""

import importlib.metadata

pinned = {}
for dist in importlib.metadata.distributions():
    if (dist.read_text('INSTALLER') or '').strip() == 'pip' and dist.metadata['Name'] != 'pip':
        pinned[dist.metadata['Name']] = dist.version
for name in sorted(pinned, key=str.lower):
    print(f'{name}=={pinned[name]}')
