"""Build of the two compiled modules: the sensor-report decoder's fast path (protocol/_speedups.c)
and the motor-command batch encoder (protocol/_motors.c).

``optional``: where no C compiler is found the install goes on without them, and the pure-Python
and numpy paths give exactly the same results, slower (the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"], optional=True),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"], optional=True),
])
