"""Build of the one compiled module (protocol/_speedups.c): the sensor-report decoder's and the
motor-command batch encoder's fast paths.

``optional``: where no C compiler is found the install goes on without it and the codec uses its
pure-Python paths, which decode exactly the same (all the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("protocol._speedups", ["protocol/_speedups.c"], libraries=["m"], optional=True)])
