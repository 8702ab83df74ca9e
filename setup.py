"""Build of the compiled modules: the sensor-report decoder's fast path (protocol/_speedups.c),
the motor-command batch encoder (protocol/_motors.c), the latency predictor's replay loop
(app/control/_replay.c), the estimator's inbox rows and fold (app/control/_inbox.c,
app/control/_fold.c), the batch sender's sendmmsg call (app/net/_sendmany.c), the batch
receiver's recvmmsg call (app/net/_recvmany.c), the 3D view's pass over the drone records
(app/view/_gather.c), the outbound log's bookkeeping (app/fleet/_outbound.c),
the engine's handling of a batch of sensor reports (app/engine/_ingest.c with ingest_commit.c), and
the gathering of a report-driven step's inputs (app/engine/_stepinputs.c).

``optional``: where no C compiler is found the install goes on without them, and the pure-Python
and numpy paths give the same results, slower — the same bytes for the codec's two, the same
doubles for the inbox, the same state to within libm's rounding for the replay and the fold
(the rest of the metadata is in pyproject.toml).
"""

from setuptools import Extension, setup

#: numpy's element rules in C, shared by the control modules.
NPMATH = "app/control/npmath.h"
#: The checks of a batch's slots, shared by the kernels that take slots.
SLOTS = "app/control/slots.h"
#: A sensor report's numbers and the parser the decoder lends the other modules (a capsule).
REPORT_NUMBERS = "protocol/reportnumbers.h"
#: Attribute access by slot, shared by the report intake and the 3D view's pass over the records.
SLOT_ATTR = "app/slotattr.h"
#: No fused multiply-adds (the default where the target has them, e.g. aarch64): the control
#: modules must round each product as numpy does, or they would not give numpy's doubles.
NUMPY_ROUNDING = ["-ffp-contract=off"]


def control_module(name: str, *headers: str) -> Extension:
    """One of the compiled control modules, ``app/control/<name>.c``, with the headers it includes."""
    return Extension(f"app.control.{name}", [f"app/control/{name}.c"], depends=[NPMATH, *headers],
                     libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True)


setup(ext_modules=[
    Extension("protocol._speedups", ["protocol/_speedups.c"], depends=["protocol/reportgrammar.h", REPORT_NUMBERS],
              optional=True),
    Extension("protocol._motors", ["protocol/_motors.c"], libraries=["m"], optional=True),
    control_module("_replay", SLOTS, "app/control/replaycore.h"),
    control_module("_fold"),
    Extension("app.control._inbox", ["app/control/_inbox.c"], depends=[REPORT_NUMBERS], optional=True),
    Extension("app.net._sendmany", ["app/net/_sendmany.c"], optional=True),
    Extension("app.net._recvmany", ["app/net/_recvmany.c"], optional=True),
    Extension("app.view._gather", ["app/view/_gather.c"], depends=[SLOT_ATTR, REPORT_NUMBERS], optional=True),
    Extension("app.fleet._outbound", ["app/fleet/_outbound.c"], depends=[SLOTS], optional=True),
    Extension("app.engine._stepinputs", ["app/engine/_stepinputs.c"], depends=[NPMATH, SLOTS],
              libraries=["m"], extra_compile_args=NUMPY_ROUNDING, optional=True),
    Extension("app.engine._ingest", ["app/engine/_ingest.c", "app/engine/ingest_commit.c"],
              depends=["app/engine/ingest.h", SLOT_ATTR, REPORT_NUMBERS], libraries=["m"],
              extra_compile_args=NUMPY_ROUNDING,
              optional=True),
])
