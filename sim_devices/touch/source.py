"""Frames of the simulated Touch, paced by a clock: the part shared by the pty, HID and sim:// forms.

Tick k samples the scenario at t = k / rate_hz (scenario time, looping if asked) and stamps it
with device time ``clock_offset_ns + k * period_ns``. With ``clock_offset_ns`` = the host's
monotonic time at start, device time equals the host monotonic clock, so another process on the
same machine (a simulated headset, a benchmark) agrees on time.

Cost is what hardware costs: ticks are sampled ``BLOCK_TICKS`` at a time through the scenario's
batched ``sample_ticks`` (one ``Rotation`` for the block) and encoded ahead, in the emitter's idle
time after a write (``prepare``), so handing out a due tick is handing out bytes. A scenario without ``sample_ticks`` is sampled tick by tick, still a block
ahead. A scenario whose mapping of t can change at run time (a scene's timeline, released when
the daemon is up) says so with ``sampling_epoch``; a block sampled under another epoch is redone.

Time, as a device keeps it (``skip_late``, the threaded emitters): a tick that cannot go out
within its own period is skipped and counted (``ticks_skipped``), never sent late in a burst, so
the rate a reader measures never exceeds the nominal one. A button click that fell in skipped
ticks is latched into the next ticks sent for as long as it was down, as the firmware would have
seen it. Without ``skip_late`` (``sim://``, read in-process as a buffered port is) every tick due
by a read is handed out, as bytes a device wrote into the port's buffer meanwhile.
"""
from __future__ import annotations

import numpy as np

from hapticalign.drivers.protocol import STATUS_CALIBRATED, STATUS_INKWELL, Frame, decode_payload, encode_frames
from hapticalign.sim_devices.physical.ticks import TickSamples, sample_one_by_one
from hapticalign.sim_devices.touch.faults import FaultSpec, parse_faults

MAX_CATCH_UP = 1000  # ticks; after a long suspend, skip ahead rather than flood the port
INKWELL_RADIUS_M = 0.01
# Ticks sampled in one batched call (about 0.4 ms of work here, then 0.1 ms to encode), and for a
# scenario with only scalar methods (tens of µs a tick there): one step of a block's work must fit
# in a tick's idle time.
BLOCK_TICKS = 256
SCALAR_BLOCK_TICKS = 8
# Skipped ticks scanned for clicks to latch (a click is 0.15 s; a longer stall's older ticks are gone).
LATCH_SCAN_TICKS = 1000
BUTTON_BITS = (0x1, 0x2)


class _Block:
    """Ticks k0 … k0 + n − 1: their samples and status, their bytes once encoded (``chunks``),
    and the key (sampling epoch, clock offset, first sequence) they were made under."""

    def __init__(self, k0: int, rows: TickSamples, status: np.ndarray, key: tuple) -> None:
        self.k0, self.n, self.key = k0, len(rows), key
        self.rows, self.status = rows, status
        self.buttons = rows.buttons
        self.chunks: list | None = None

    def holds(self, k: int, key: tuple) -> bool:
        return self.k0 <= k < self.k0 + self.n and self.key == key


class FrameSource:
    """Encodes tick after tick from ``scenario`` (stylus_pose(t) -> Pose T_D_P, buttons(t), joints(t),
    optionally the batched ``sample_ticks(times, joints)``)."""

    def __init__(self, scenario, rate_hz: float = 1000.0, faults: "FaultSpec | str | None" = None, *,
                 seed: int = 0, clock_offset_ns: int = 0, loop: bool = True, joints: bool = True,
                 hid: bool = False, first_sequence: int = 0, skip_late: bool = False) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.scenario = scenario
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / rate_hz))
        self.faults = parse_faults(faults)
        self.rng = np.random.default_rng(seed)
        self.clock_offset_ns = int(clock_offset_ns)
        self.loop = loop
        self.joints = joints
        self.hid = hid
        self.first_sequence = first_sequence
        self.skip_late = skip_late
        self.k = 0
        self.t0_ns: int | None = None
        self._block: _Block | None = None   # the block holding tick k
        self._next: _Block | None = None    # the one after it, made ahead in idle time
        self._latched: dict[int, int] = {}   # button bit -> ticks it is still to be reported down
        self.last_sequences: list[int] = []
        self.frames_encoded = 0
        self.frames_suppressed = 0     # ticks a fault took out (stall, drop) or a long suspend skipped
        self.ticks_skipped = 0         # ticks that could not go out within their period (skip_late)
        self.skip_log: list | None = None  # optional: (first sequence, ticks) of each skip, for tests and benches
        self.blocks_sampled = 0
        # where a docked stylus sits in {D} (the OpenHaptics origin is not the inkwell)
        self.home = np.asarray(getattr(scenario, "inkwell_position_m", np.zeros(3)), dtype=float)
        self._has_epoch = hasattr(scenario, "sampling_epoch")

    @property
    def duration_s(self) -> float:
        return float(getattr(self.scenario, "duration_s", float("inf")))

    @property
    def finished(self) -> bool:
        """True once every tick up to duration_s has been emitted (never when looping)."""
        return not self.loop and self.k * self.period_ns / 1e9 > self.duration_s

    def start(self, now_ns: int) -> None:
        self.t0_ns = int(now_ns)
        self.k = 0

    def warm_up(self) -> None:
        """Sample and encode one block once, so that first calls' costs (imports, caches) fall
        before the device starts keeping time rather than on its first ticks."""
        self._encode(self._fill(0))
        self._block = self._next = None

    def next_due_ns(self) -> int:
        return self.t0_ns + self.k * self.period_ns

    @property
    def ticks_per_loop(self) -> int | None:
        d = self.duration_s
        return int(d * 1e9 // self.period_ns) + 1 if np.isfinite(d) and d > 0 else None

    def scenario_time_s(self, k: int) -> float:
        """Scenario time of tick k: looping restarts on a tick, so tick k and k + ticks_per_loop agree."""
        return float(self.scenario_times_s(np.array([k]))[0])

    def scenario_times_s(self, ks: np.ndarray) -> np.ndarray:
        n = self.ticks_per_loop
        ks = np.asarray(ks, dtype=np.int64)
        if self.loop and n:
            ks = ks % n
        t = ks * self.period_ns / 1e9
        return np.minimum(t, self.duration_s) if n else t

    # -- sampling ------------------------------------------------------------------------------
    def _key(self) -> tuple:
        epoch = self.scenario.sampling_epoch if self._has_epoch else None
        return (epoch, self.clock_offset_ns, self.first_sequence)

    def sample(self, ks) -> TickSamples:
        """The scenario at ticks ``ks``, batched where the scenario can be."""
        times = self.scenario_times_s(ks)
        batched = getattr(self.scenario, "sample_ticks", None)
        return batched(times, self.joints) if batched is not None else sample_one_by_one(self.scenario, times, self.joints)

    def _last_tick(self) -> int | None:
        """The last tick of a scenario that does not loop (None: no end)."""
        if self.loop or not np.isfinite(self.duration_s):
            return None
        return int(self.duration_s * 1e9 // self.period_ns)

    def _fill(self, k: int) -> _Block:
        batched = hasattr(self.scenario, "sample_ticks")
        end = k + (BLOCK_TICKS if batched else SCALAR_BLOCK_TICKS)
        last = self._last_tick()
        if last is not None:
            end = min(end, last + 1)
        ks = np.arange(k, max(end, k + 1))
        rows = self.sample(ks)
        status = np.full(len(ks), STATUS_CALIBRATED)
        status[np.linalg.norm(rows.positions_m - self.home, axis=1) < INKWELL_RADIUS_M] |= STATUS_INKWELL
        self.blocks_sampled += 1
        return _Block(k, rows, status, self._key())

    def _encode(self, b: _Block, buttons=None) -> list[bytes]:
        """Block b's frames as bytes (with ``buttons`` in place of the sampled masks, when given)."""
        ks = np.arange(b.k0, b.k0 + b.n, dtype=np.int64)
        r = b.rows
        j = r.joints_rad
        return encode_frames(self.first_sequence + ks, self.clock_offset_ns + ks * self.period_ns,
                             r.positions_m * 1000.0, r.rotations.transpose(0, 2, 1).reshape(-1, 9),
                             r.buttons if buttons is None else buttons, b.status,
                             None if j is None else j[:, :3], None if j is None else j[:, 3:6], hid=self.hid)

    def _block_for(self, k: int) -> _Block:
        key = self._key()
        for b in (self._block, self._next):
            if b is not None and b.holds(k, key):
                if b is self._next:
                    self._block, self._next = b, None
                return b
        self._block, self._next = self._fill(k), None
        return self._block

    def _chunk(self, k: int) -> bytes:
        b = self._block_for(k)
        if b.chunks is None:
            b.chunks = self._encode(b)
        return b.chunks[k - b.k0]

    def frame(self, k: int) -> Frame:
        """Tick k as a Frame (sequence and device time stamped), decoded from its bytes."""
        data = self._chunk(k)
        head = 1 if self.hid else 2            # report id, or sync
        return decode_payload(data, head + 2, data[head + 1])

    def prepare(self) -> None:
        """One step of the work ahead of the next ticks, for an emitter's idle time after a write
        (each step well under a period): encode this block, else sample the next one when this
        one runs out within a block, else encode it. Ticks not prepared are made when due."""
        if self.t0_ns is None or self.finished:
            return
        key = self._key()
        b = self._block
        if b is None or not b.holds(self.k, key):
            self._block_for(self.k)
        elif b.chunks is None:
            b.chunks = self._encode(b)
        else:
            after = b.k0 + b.n
            last = self._last_tick()
            nxt = self._next
            if nxt is None or not nxt.holds(after, key):
                if last is None or after <= last:
                    self._next = self._fill(after)
            elif nxt.chunks is None:
                nxt.chunks = self._encode(nxt)

    # -- emitting ------------------------------------------------------------------------------
    def due(self, now_ns: int) -> list[bytes]:
        """Encoded chunks (stream bytes or HID reports) due by ``now_ns``, faults applied: with
        ``skip_late`` only the newest due tick (older ones are skipped), else every tick due.
        ``last_sequences`` then holds each chunk's sequence number (-1 for injected garbage)."""
        if self.t0_ns is None:
            self.start(now_ns)
        n = (now_ns - self.t0_ns) // self.period_ns + 1 - self.k
        if n <= 0:
            self.last_sequences = []
            return []
        f = self.faults   # read each call: a test may add a stall while the device runs
        if n == 1 and not (f.stall or f.drop or self._latched or f.any_frame_fault):
            # the emitter's every tick: the next frame's bytes, from the block made ahead
            k, b = self.k, self._block
            if b is not None and b.chunks is not None and b.k0 <= k < b.k0 + b.n and b.key == self._key() and \
                    (self.loop or k * self.period_ns <= self.duration_s * 1e9):
                self.k = k + 1
                self.frames_encoded += 1
                self.last_sequences = [(self.first_sequence + k) & 0xFFFFFFFF]
                return [b.chunks[k - b.k0]]
        self.last_sequences = seqs = []
        if self.skip_late and n > 1:
            self._skip(n - 1)
            n = 1
        elif n > MAX_CATCH_UP:
            self.frames_suppressed += n - MAX_CATCH_UP
            self.k += n - MAX_CATCH_UP
            n = MAX_CATCH_UP
        out = []
        for _ in range(n):
            k = self.k
            if not self.loop and k * self.period_ns / 1e9 > self.duration_s:
                break
            self.k += 1
            chunks = self._emit(k)
            if chunks:
                seqs.extend([-1] * (len(chunks) - 1))
                seqs.append((self.first_sequence + k) & 0xFFFFFFFF)
                out.extend(chunks)
        return out

    def _skip(self, count: int) -> None:
        """Ticks k … k + count − 1 are past their deadline: skip them, keeping their clicks."""
        last = self._last_tick()
        if last is not None:
            count = min(count, max(0, last + 1 - self.k))
        scan = np.arange(self.k + max(0, count - LATCH_SCAN_TICKS), self.k + count)
        if len(scan):
            b, key = self._block, self._key()
            inside = b is not None and b.holds(int(scan[0]), key) and b.holds(int(scan[-1]), key)
            masks = b.buttons[scan - b.k0] if inside else self.sample(scan).buttons
            for bit in BUTTON_BITS:
                down = int(np.count_nonzero(masks & bit))
                if down:
                    self._latched[bit] = max(self._latched.get(bit, 0), down)
        self.ticks_skipped += count
        if self.skip_log is not None and count:
            self.skip_log.append(((self.first_sequence + self.k) & 0xFFFFFFFF, count))
        self.k += count

    def _with_latched(self, k: int, data: bytes) -> bytes:
        """Tick k's bytes with the latched clicks' bits set (re-encoded only where they add one)."""
        b = self._block_for(k)
        i = k - b.k0
        mask = int(b.buttons[i])
        extra = 0
        for bit in list(self._latched):
            extra |= bit
            self._latched[bit] -= 1
            if self._latched[bit] <= 0:
                del self._latched[bit]
        if extra & ~mask:
            one = _Block(k, b.rows.take(np.array([i])), b.status[i:i + 1], b.key)
            data = self._encode(one, np.array([mask | extra]))[0]
        return data

    def _emit(self, k: int) -> list[bytes]:
        parts = self.made(k)
        if parts is None:
            return []
        garbage, data, _ = parts
        return [garbage, data] if garbage else [data]

    def made(self, k: int) -> "tuple[bytes, bytes, bool] | None":
        """Tick k as the firmware makes it, faults applied: (injected garbage before it, the
        frame's bytes, whether the frame is whole and honest), or None when a fault took the tick
        out. Clicks latched by ``_skip`` are set in first; the native clock latches its own."""
        f = self.faults
        if f.stall and f.stalled(k * self.period_ns / 1e9):
            self.frames_suppressed += 1
            return None
        if f.drop and self.rng.random() < f.drop:
            self.frames_suppressed += 1
            return None
        data = self._chunk(k)
        if self._latched:
            data = self._with_latched(k, data)
        self.frames_encoded += 1
        if not f.any_frame_fault:
            return b"", data, True
        garbage = b""
        whole = True
        if f.garbage and self.rng.random() < f.garbage:
            garbage = self.rng.bytes(int(self.rng.integers(1, 65)))
        if f.bitflip and self.rng.random() < f.bitflip:
            b = bytearray(data)
            bit = int(self.rng.integers(0, len(b) * 8))
            b[bit // 8] ^= 1 << (bit % 8)
            data, whole = bytes(b), False
        if f.truncate and self.rng.random() < f.truncate:
            data, whole = data[: int(self.rng.integers(1, len(data)))], False
        return garbage, data, whole

    def clean_run(self, k: int, end: int) -> "tuple[bytes, bytes, int] | None":
        """Ticks k … up to ``end`` − 1 within k's block, when no fault or latched click touches
        them: (their bytes, their button masks, the frame length); else None (``made`` a tick at a time)."""
        f = self.faults
        if f.stall or f.drop or f.any_frame_fault or self._latched:
            return None
        b = self._block_for(k)
        if b.chunks is None:
            b.chunks = self._encode(b)
        i, j = k - b.k0, min(end, b.k0 + b.n) - b.k0
        return b"".join(b.chunks[i:j]), (b.buttons[i:j] & 0xFF).astype(np.uint8).tobytes(), len(b.chunks[i])

    def buttons_at(self, k: int) -> int:
        """Tick k's sampled button mask."""
        b = self._block_for(k)
        return int(b.buttons[k - b.k0])

    def buttons_down(self, k0: int, k1: int) -> dict[int, int]:
        """Ticks in [k0, k1) each button bit was down (the newest LATCH_SCAN_TICKS of them): the
        clicks to latch when those ticks were skipped."""
        scan = np.arange(max(k0, k1 - LATCH_SCAN_TICKS), k1)
        last = self._last_tick()
        if last is not None:
            scan = scan[scan <= last]
        if not len(scan):
            return {}
        masks = self.sample(scan).buttons
        return {bit: int(np.count_nonzero(masks & bit)) for bit in BUTTON_BITS}
