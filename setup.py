"""Build of the compiled modules: the sensor-report decoder's fast path (protocol/_speedups.c),
the motor-command batch encoder (protocol/_motors.c), the latency predictor's replay loop
(app/control/_replay.c), the PID bank's update (app/control/_pidstep.c), the fleet controller's
whole cascade (app/control/_cascade.c), the estimator's inbox rows and fold (app/control/_inbox.c,
app/control/_fold.c), and the batch sender's sendmmsg call (app/net/_sendmany.c).

``optional``: where no C compiler is found the install goes on without them, and the pure-Python
and numpy paths give the same results, slower — the same bytes for the codec's two, the same
doubles for the PID update and the inbox, the same state to within libm's rounding for the replay,
the fold and the cascade (the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

#: numpy's element rules in C, shared by the control modules.
NPMATH = "app/control/npmath.h"
#: One PID loop's update, shared by the bank update and the cascade.
PIDCORE = "app/control/pidcore.h"
#: The cascade's shared definitions and its mixer.
CASCADE = ["app/control/cascade.h", "app/control/mixcore.h"]
#: No fused multiply-adds (the default where the target has them, e.g. aarch64): the control
#: modules must round each product as numpy does, or they would not give numpy's doubles.
NUMPY_ROUNDING = ["-ffp-contract=off"]

setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"], optional=True),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"], optional=True),
    *(Extension(f"app.control.{name}", [f"app/control/{name}.c"], depends=[NPMATH], libraries=["m"],
                extra_compile_args=NUMPY_ROUNDING, optional=True) for name in ("_replay", "_fold")),
    Extension("app.control._pidstep", ["app/control/_pidstep.c"], depends=[NPMATH, PIDCORE], libraries=["m"],
              extra_compile_args=NUMPY_ROUNDING, optional=True),
    Extension("app.control._cascade", ["app/control/_cascade.c"], depends=[NPMATH, PIDCORE, *CASCADE],
              libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True),
    Extension("app.control._inbox", ["app/control/_inbox.c"], optional=True),
    Extension("app.net._sendmany", ["app/net/_sendmany.c"], optional=True),
])
