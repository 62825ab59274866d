"""Fault injection spec for the simulated Touch: ``--faults SPEC``.

SPEC is a comma-separated list; probabilities are per frame, times are seconds since start::

    garbage=P        insert 1..64 random bytes before a frame (stream) / send a random report (HID)
    bitflip=P        flip one random bit of a frame
    truncate=P       cut a frame short at a random byte
    drop=P           skip a frame (the sequence number still advances: a gap)
    stall=AT+DUR     send nothing for DUR s from AT s (sequence advances)
    unplug=AT+DUR    close the pty (HID: remove the device) at AT s, replug after DUR s
    eperm            the port exists but cannot be opened (pty mode 000; HID open fails)

Example: ``garbage=0.01,bitflip=0.001,stall=2+0.5,unplug=4+1``. Items may repeat (two stalls).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hapticalign.errors import ConfigError

PROBABILITIES = ("garbage", "bitflip", "truncate", "drop")
WINDOWS = ("stall", "unplug")


@dataclass
class FaultSpec:
    garbage: float = 0.0
    bitflip: float = 0.0
    truncate: float = 0.0
    drop: float = 0.0
    stall: list = field(default_factory=list)   # [(at_s, dur_s)]
    unplug: list = field(default_factory=list)  # [(at_s, dur_s)]
    eperm: bool = False

    @property
    def any_frame_fault(self) -> bool:
        return bool(self.garbage or self.bitflip or self.truncate or self.drop or self.stall)

    def frame_faults_key(self) -> tuple:
        """What decides the frames a tick makes (an emitter that makes ticks ahead makes them again
        when it changes: a test may add a stall while the device runs)."""
        return (self.garbage, self.bitflip, self.truncate, self.drop, tuple(self.stall))

    def stalled(self, t_s: float) -> bool:
        return any(at <= t_s < at + dur for at, dur in self.stall)


def parse_faults(spec: "str | FaultSpec | None") -> FaultSpec:
    """Parse a ``--faults`` string; ConfigError names the bad item."""
    if spec is None or spec == "":
        return FaultSpec()
    if isinstance(spec, FaultSpec):
        return spec
    out = FaultSpec()
    for raw in str(spec).split(","):
        item = raw.strip()
        if not item:
            continue
        name, _, value = item.partition("=")
        name = name.strip()
        if name == "eperm":
            if value:
                raise ConfigError(f"faults: 'eperm' takes no value (got {item!r})")
            out.eperm = True
        elif name in PROBABILITIES:
            try:
                p = float(value)
            except ValueError:
                raise ConfigError(f"faults: {name} needs a probability, e.g. {name}=0.01 (got {item!r})") from None
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"faults: {name}={p} is not a probability in [0, 1]")
            setattr(out, name, p)
        elif name in WINDOWS:
            at_s, plus, dur_s = value.partition("+")
            try:
                at, dur = float(at_s), float(dur_s)
            except ValueError:
                raise ConfigError(f"faults: {name} needs AT+DURATION seconds, e.g. {name}=2+0.5 (got {item!r})") from None
            if not plus or at < 0 or dur <= 0:
                raise ConfigError(f"faults: {name}={value}: need AT >= 0 and DURATION > 0 seconds")
            getattr(out, name).append((at, dur))
        else:
            known = ", ".join(PROBABILITIES + WINDOWS + ("eperm",))
            raise ConfigError(f"faults: unknown fault {name!r} (known: {known})")
    return out
