"""Point the ROS 2 wheels' CMake exports at this interpreter's include directories.

The ros-jazzy-* wheels are built in a manylinux container, and the CMake export files of
every interface package (share/<pkg>/cmake/export_<pkg>__rosidl_generator_pyExport.cmake)
name that machine's Python and numpy include directories (/opt/python/cp311-cp311/...).
CMake refuses imported targets whose include directories do not exist, so building any
interface package on top of them (robbit_msgs) fails until the paths are rewritten to the
ones of the interpreter that runs here.

Idempotent: once rewritten, the foreign paths are gone and a second run changes nothing.
Usage: python fix_wheel_cmake_exports.py PREFIX   (PREFIX = the venv, the ROS prefix)
"""

import pathlib
import re
import sys
import sysconfig

import numpy

# The builder's include dirs as they appear in the exports (any cp3XY tag, any numpy layout).
FOREIGN_PYTHON_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+/include/python3\.\d+')
FOREIGN_NUMPY_INCLUDE = re.compile(
    r'/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include'
)


def main(prefix: str) -> int:
    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    if not pathlib.Path(python_include, 'Python.h').is_file():
        print(
            f'error: Python headers not found in {python_include}: install the development '
            'package of this Python (Debian: apt-get install python3.11-dev)',
            file=sys.stderr,
        )
        return 1
    changed = 0
    for export in pathlib.Path(prefix, 'share').glob('*/cmake/*Export*.cmake'):
        text = export.read_text()
        fixed = FOREIGN_NUMPY_INCLUDE.sub(numpy_include, text)
        fixed = FOREIGN_PYTHON_INCLUDE.sub(python_include, fixed)
        if fixed != text:
            export.write_text(fixed)
            changed += 1
    print(f'wheel CMake exports: {changed} file(s) rewritten to {python_include}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else sys.prefix))
