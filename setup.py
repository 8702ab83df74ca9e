"""Build of the compiled modules: the sensor-report parser (protocol/_speedups.c), the
motor-command batch encoder (protocol/_motors.c), the latency predictor's replay loop
(app/control/_replay.c), the PID bank's update (app/control/_pidstep.c), the fleet controller's
whole cascade (app/control/_cascade.c), the estimator's fold (app/control/_fold.c), the batch
sender's sendmmsg call (app/net/_sendmany.c), the batch receiver's recvmmsg call
(app/net/_recvmany.c), the outbound log's bookkeeping (app/fleet/_outbound.c), and the gathering
of a report-driven step's inputs (app/engine/_stepinputs.c).

``optional``: where no C compiler is found the install goes on without them, and the pure-Python
and numpy paths give the same results, slower — the same bytes for the codec's two, the same
doubles for the PID update, the same state to within libm's rounding for the replay,
the fold and the cascade (the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

#: numpy's element rules in C, shared by the control modules.
NPMATH = "app/control/npmath.h"
#: One PID loop's update, shared by the bank update and the cascade.
PIDCORE = "app/control/pidcore.h"
#: The cascade's shared definitions and its mixer.
CASCADE = ["app/control/cascade.h", "app/control/mixcore.h"]
#: The checks of a batch's slots, shared by the kernels that take slots.
SLOTS = "app/control/slots.h"
#: A sensor report's numbers as the parser reads them.
REPORT_NUMBERS = "protocol/reportnumbers.h"
#: No fused multiply-adds (the default where the target has them, e.g. aarch64): the control
#: modules must round each product as numpy does, or they would not give numpy's doubles.
NUMPY_ROUNDING = ["-ffp-contract=off"]


def control_module(name: str, *headers: str) -> Extension:
    """One of the compiled control modules, ``app/control/<name>.c``, with the headers it includes."""
    return Extension(f"app.control.{name}", [f"app/control/{name}.c"], depends=[NPMATH, *headers],
                     libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True)


setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"],
              depends=["protocol/reportgrammar.h", REPORT_NUMBERS],
              optional=True),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"], optional=True),
    control_module("_replay", SLOTS, "app/control/replaycore.h"),
    control_module("_fold"),
    control_module("_pidstep", PIDCORE),
    control_module("_cascade", PIDCORE, SLOTS, *CASCADE),
    Extension("app.net._sendmany", ["app/net/_sendmany.c"], optional=True),
    Extension("app.net._recvmany", ["app/net/_recvmany.c"], optional=True),
    Extension("app.fleet._outbound", ["app/fleet/_outbound.c"], depends=[SLOTS], optional=True),
    Extension("app.engine._stepinputs", ["app/engine/_stepinputs.c"], depends=[NPMATH, SLOTS],
              libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True),
])
