from app.fleet.drone import Address

BATCH: int
READ_BYTES: int
SOCKADDR_BYTES: int

def send(fd: int, datagrams: list[bytes], names: bytes, count: int, /) -> int: ...
def receive(
    fd: int, limit: int, payload: bytearray, senders: dict[bytes, Address], senders_limit: int, /
) -> tuple[list[bytes], list[Address]]: ...
