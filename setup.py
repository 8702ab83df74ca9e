"""Build of the one compiled module, the sensor-report decoder's fast path (protocol/_speedups.c).

``optional``: where no C compiler is found the install goes on without it and the codec uses its
pure-Python paths, which decode exactly the same (all the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("protocol._speedups", ["protocol/_speedups.c"], optional=True)])
