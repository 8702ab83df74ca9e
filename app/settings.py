"""Server settings: every option of `dumbdrone serve`, also from ``DUMBDRONE_*`` environment variables."""

from __future__ import annotations

import secrets
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.net.impairment import ImpairmentConfig

#: A listener on every address is reached on the machine's own loopback.
WILDCARD_HOSTS = {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "::1"}


class ServerSettings(BaseSettings):
    """Validated on construction; a bad value raises ``pydantic.ValidationError`` naming the field."""

    model_config = SettingsConfigDict(env_prefix="DUMBDRONE_", frozen=True, extra="forbid")

    udp_host: str = "127.0.0.1"
    udp_port: int = Field(14444, ge=0, le=65535)
    http_host: str = "127.0.0.1"
    http_port: int = Field(8000, ge=0, le=65535)
    viser_host: str = "127.0.0.1"
    viser_port: int = Field(8080, ge=0, le=65535)
    view: bool = True
    max_drones: int = Field(4096, ge=1, le=100_000)
    control_hz: float = Field(50.0, gt=0.0, le=1000.0)
    #: Answer each report at once with a command of its own; the ticks then command only the drones
    #: no report answered since the previous tick (each drone still hears the control rate).
    control_on_report: bool = False
    #: With ``control_on_report``: how long a report-driven step waits after the first report of a
    #: batch for more (0: each burst the loop reads at once). More wait, fewer steps: less CPU,
    #: more latency.
    report_batch_ms: float = Field(0.0, ge=0.0, le=100.0)
    #: With ``control_on_report`` and no batch wait: the most reports the socket is read for at a
    #: time, each batch answered by one step before the next is read. Larger: fewer steps (less CPU
    #: at large fleets), a longer wait for the batch's first report.
    #: (app.net.udp's STEP_BATCH and batchrecv's BATCH, not imported here: a test holds them equal.)
    step_batch: int = Field(32, ge=1, le=256)
    latency_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    jitter_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    loss_pct: float = Field(0.0, ge=0.0, le=100.0)
    seed: int = 0
    db: Path | None = None
    lost_after_s: float = Field(1.0, gt=0.0, le=60.0)
    #: A drone lost or disconnected this long gives its slot back (and its flight is closed); one
    #: that never sent a report, as soon as it is lost. Its id is not reused.
    forget_after_s: float = Field(10.0, gt=0.0, le=86_400.0)
    #: Registrations a second from new addresses, all hosts together (a burst of as many).
    register_rate_hz: float = Field(1000.0, gt=0.0, le=1_000_000.0)
    #: Registrations a second from new addresses of one host (a burst of as many): less than
    #: ``register_rate_hz``, so one flooding host leaves the rest to the others.
    register_per_source_hz: float = Field(500.0, gt=0.0, le=1_000_000.0)
    #: Registrations a second from addresses already registered (a budget newcomers cannot spend).
    reregister_rate_hz: float = Field(1000.0, gt=0.0, le=1_000_000.0)
    takeoff_altitude_m: float = Field(2.0, gt=0.0, le=500.0)
    landing_speed_m_s: float = Field(0.6, gt=0.0, le=5.0)
    low_battery_pct: float = Field(20.0, ge=0.0, le=100.0)
    airborne_above_m: float = Field(0.4, ge=0.0, le=100.0)
    latency_compensation: bool = True
    console: bool = True
    drone_keys: Path | None = None
    allow_unauthenticated: bool = False
    api_token: str | None = Field(None, min_length=16, max_length=256)
    #: The largest request body the API reads (413 beyond it, refused before it is read).
    http_body_limit_bytes: int = Field(64 * 1024, ge=1024, le=16 * 1024 * 1024)
    #: Host names the API answers besides its bind address and loopback's (``localhost``,
    #: ``127.0.0.1``, ``[::1]``), e.g. a name the operator gives the machine; without a token every
    #: other ``Host`` is refused (what a DNS-rebinding page sends).
    allowed_hosts: tuple[str, ...] = ()
    #: Who this server is, new at every start unless given (`dumbdrone up` gives the server it
    #: starts one, and commands it only once ``GET /api/health`` answers with it).
    instance_id: str = Field(default_factory=lambda: secrets.token_hex(8), min_length=1, max_length=64)
    #: The console's address as the operator's browser reaches it (a container's published port,
    #: say); by default the API's own address, the machine's loopback where the API binds every one.
    console_url: str | None = Field(None, pattern=r"^https?://")

    @model_validator(mode="after")
    def _ports_differ(self) -> ServerSettings:
        if self.http_port and self.http_port == self.viser_port:
            raise ValueError("http_port and viser_port must differ")
        return self

    def console_address(self) -> str:
        """The console's address, without the token, ending in '/'."""
        if self.console_url is not None:
            return self.console_url.rstrip("/") + "/"
        host = WILDCARD_HOSTS.get(self.http_host, self.http_host)
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.http_port}/"

    def impairment(self) -> ImpairmentConfig:
        return ImpairmentConfig.symmetric(self.latency_ms, self.jitter_ms, self.loss_pct)
