"""Build of the C modules: the sensor-report parser (protocol/_speedups.c, datagrams to numbers),
the motor-command batch encoder (protocol/_motors.c) and the sendmmsg/recvmmsg shim
(app/net/_mmsg.c). They touch no Python object internals and use no private CPython API; the
pure-Python codec in protocol/ is the reference the tests hold the first two to. All three are
required: the install needs a C compiler (the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

#: The report grammar the parser is built from.
REPORT_GRAMMAR = ["protocol/reportgrammar.h", "protocol/reportnumbers.h"]

setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"], depends=REPORT_GRAMMAR),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"]),
    Extension("app.net._mmsg", ["app/net/_mmsg.c"]),
])
