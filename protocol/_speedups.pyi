from protocol.messages import Echo, SensorReport

def decode_report(data: bytes) -> SensorReport | None: ...
def configure(
    table: tuple[tuple[str, str, tuple[int, ...], tuple[tuple[float, float], ...], bool], ...],
    limits: tuple[int, int, int, int],
    report_class: type[SensorReport],
    echo_class: type[Echo],
) -> None: ...
def report_numbers(
    data: object,
) -> tuple[int, int, int, int, tuple[tuple[float, ...] | None, ...]] | None: ...

report_parser: object
def report_field(data: bytes, index: int, /) -> float | tuple[float, ...] | None: ...
