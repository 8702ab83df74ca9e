"""Build of the C modules: the sensor-report parser (protocol/_speedups.c, datagrams to numbers),
the motor-command batch encoder (protocol/_motors.c) and the sendmmsg/recvmmsg shim
(app/net/_mmsg.c). They touch no Python object internals and use no private CPython API; the
pure-Python codec in protocol/ is the reference the tests hold the first two to. All three are
required: the install needs a C compiler (the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

#: The pieces of the report grammar the parser shares with its tests' reference.
REPORT_GRAMMAR = ["protocol/reportgrammar.h", "protocol/reportnumbers.h"]
#: numpy's element rules in C, shared by the control modules.
NPMATH = "app/control/npmath.h"
PIDCORE = "app/control/pidcore.h"
CASCADE = ["app/control/cascade.h", "app/control/mixcore.h"]
SLOTS = "app/control/slots.h"
NUMPY_ROUNDING = ["-ffp-contract=off"]


def control_module(name: str, *headers: str) -> Extension:
    return Extension(f"app.control.{name}", [f"app/control/{name}.c"], depends=[NPMATH, *headers],
                     libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True)


setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"], depends=REPORT_GRAMMAR),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"]),
    Extension("app.net._mmsg", ["app/net/_mmsg.c"]),
    control_module("_pidstep", PIDCORE),
    control_module("_cascade", PIDCORE, SLOTS, *CASCADE),
])
