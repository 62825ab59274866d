"""The simulated Touch on a real pty: what a bridge or a microcontroller would look like to the daemon.

Writes protocol frames at ``rate_hz`` to the master side of a pty; readers open the slave path
(``pty_path``) or the stable symlink ``link``. ``unplug()`` closes the pty (readers see the port
vanish, the link is removed, as udev removes /dev/hapticalign-touch); ``replug()`` opens a new pty
behind the same link. A writer thread keeps time as the device does: one frame a tick, on the
tick grid; a tick it could not write within its period (the host starved it) is skipped and
counted, never written late in a burst (FrameSource ``skip_late``).

Where the machine has a C compiler, the tick grid is kept in C (``native_clock``: a 1 kHz Python
loop alone costs more than hardware may) and this object's thread only makes frames ahead; else
the thread keeps time itself. ``native=False`` asks for the Python clock.
"""
from __future__ import annotations

import collections
import os
import threading
import time
import tty

from hapticalign.drivers.protocol import HEADER_SIZE, SYNC
from hapticalign.sim_devices.touch import native_clock
from hapticalign.sim_devices.touch.faults import parse_faults
from hapticalign.sim_devices.worker import SimWorker, sleep_until_due
from hapticalign.sim_devices.touch.source import FrameSource

CLOCKS = ("scenario", "monotonic", "wall")
# where the native clock sets a latched click in a stream frame, and the CRC-32 it makes again:
# sync | version | length | content | buttons ..., the CRC over version … payload (drivers/protocol.py)
BUTTONS_AT = HEADER_SIZE + 1
CRC_FROM = len(SYNC)
START_AHEAD_NS = 20_000_000


def clock_offset(clock: "str | int") -> int:
    """Device-time offset (ns): 0 for scenario time, now for 'monotonic' or 'wall', or an int as given."""
    if isinstance(clock, int):
        return clock
    if clock == "scenario":
        return 0
    if clock == "monotonic":
        return time.monotonic_ns()
    if clock == "wall":
        return time.time_ns()
    raise ValueError(f"clock must be one of {CLOCKS} or an int offset in ns, got {clock!r}")


class SimTouch(SimWorker):
    """Simulated Touch on a pty. ``start()``/``stop()``; ``pty_path``; ``link``; ``unplug()``/``replug()``."""

    def __init__(self, scenario, rate_hz: float = 1000.0, faults=None, *, link: str | None = None,
                 seed: int = 0, clock: "str | int" = "scenario", loop: bool = True, joints: bool = True,
                 first_sequence: int = 0, backlog_s: float = 0.25, native: bool | None = None) -> None:
        self.faults = parse_faults(faults)
        self.link = link
        self._clock = clock
        self.source = FrameSource(scenario, rate_hz, self.faults, seed=seed, loop=loop, joints=joints,
                                  first_sequence=first_sequence, skip_late=True)
        self.pty_path: str | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._lock = threading.Lock()
        self._init_worker()
        self._plan: list = []  # [(elapsed_s, "unplug"|"replug")]
        self._pending: collections.deque = collections.deque()  # (chunk, sequence) not yet written
        self._pending_off = 0  # bytes of the first pending chunk already written
        self._pending_bytes = 0
        # bytes of backlog allowed: backlog_s of the largest frames
        self._backlog_max = int(backlog_s * rate_hz * 96) + 96
        self.frames_written = 0
        self.frames_dropped = 0
        self.max_late_ns = 0
        self.write_blocked = 0
        self.bytes_written = 0
        self.unplugs = 0
        self.started_ns = 0
        # optional: [(monotonic ns when the write began, sequence, 1)] per frame written, for benchmarks
        self.write_log: list | None = None
        self._want_native = native is not False
        self._native: native_clock.NativeClock | None = None
        self._clock_thread: threading.Thread | None = None
        self.clock_kind: str | None = None   # "native" or "python", once started
        self._native_ticks = 0

    # -- pty ---------------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # before any reader: no echo, no CR/NL translation of binary frames
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        if self.faults.eperm:
            os.chmod(path, 0)
        self._master, self._slave, self.pty_path = master, slave, path
        if self._native is not None:
            self._native.set_fd(master)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(path, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        if self._native is not None:
            self._native.set_fd(-1)     # before the close: the clock never writes to a reused fd
        if self.link and os.path.islink(self.link):
            try:
                os.unlink(self.link)
            except FileNotFoundError:
                pass
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None
        self.pty_path = None
        self.frames_dropped += sum(1 for _ in self._pending)
        self._pending.clear()
        self._pending_off = 0
        self._pending_bytes = 0

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def unplug(self) -> None:
        """Close the pty as a USB unplug would: readers get an error, the link disappears."""
        with self._lock:
            if self._master is not None:
                self._close_pty()
                self.unplugs += 1

    def replug(self) -> None:
        """A new pty behind the same link (its /dev/pts number usually differs)."""
        with self._lock:
            if self._master is None:
                self._open_pty()

    # -- run ---------------------------------------------------------------------------------
    thread_name = "sim-touch"

    def _on_start(self) -> None:
        lib = native_clock.load() if self._want_native else None   # built before the clock starts
        self.source.warm_up()
        self._open_pty()
        # tick 0 a little ahead, for the first ticks to be made before it is due
        self.started_ns = time.monotonic_ns() + START_AHEAD_NS
        # 'monotonic': tick k is due at exactly started_ns + k * period, and stamped so
        self.source.clock_offset_ns = self.started_ns if self._clock == "monotonic" else clock_offset(self._clock)
        self.source.start(self.started_ns)
        if lib is not None:
            frame = self.source._chunk(0)
            self._native = native_clock.NativeClock(
                lib, t0_ns=self.started_ns, period_ns=self.source.period_ns,
                frame_layout=(BUTTONS_AT, CRC_FROM, len(frame) - 4), backlog_bytes=self._backlog_max,
                first_sequence=self.source.first_sequence, write_log=self.write_log is not None,
                skip_log=self.source.skip_log is not None)
            self._native.set_fd(self._master)
            self._made = 0
            self._make_ahead(native_clock.LEAD_TICKS)     # the first ticks are made before the clock starts
        self.clock_kind = "native" if self._native is not None else "python"
        plan = []
        for at, dur in self.faults.unplug:
            plan += [(at, "unplug"), (at + dur, "replug")]
        self._plan = sorted(plan)

    def _on_stop(self) -> None:
        with self._lock:
            self._close_pty()
        if self._native is not None:
            self._sync_native()
            self._native.close()
            self._native = None

    @property
    def running(self) -> bool:
        if self._thread is None or not self._thread.is_alive():
            return False
        if self._native is not None:
            return not self._native.stats()["ended"]
        return not self.source.finished

    def _run(self) -> None:
        if self._native is not None:
            self._feed_native()
        else:
            self._run_python_clock()

    def _run_actions(self, now: int) -> None:
        elapsed = (now - self.started_ns) / 1e9
        while self._plan and self._plan[0][0] <= elapsed:
            _, action = self._plan.pop(0)
            self.unplug() if action == "unplug" else self.replug()

    # -- the native clock's feeder -------------------------------------------------------------
    def _clock_main(self) -> None:
        self._take_priority()
        self._native.run()

    def _feed_native(self) -> None:
        """Keep the native clock's ring ``LEAD_TICKS`` ahead, on this thread, until stopped or the
        scenario's last tick is made; the clock thread keeps time meanwhile."""
        clock, src, stop = self._native, self.source, self._stop
        self._clock_thread = threading.Thread(target=self._clock_main, name="sim-touch-clock", daemon=True)
        self._clock_thread.start()
        last = src._last_tick()
        key = (src._key(), self.faults.frame_faults_key())
        try:
            while not stop.is_set():
                now = time.monotonic_ns()
                if self._plan:
                    self._run_actions(now)
                sent, _ = clock.cursor()
                if (src._key(), self.faults.frame_faults_key()) != key:
                    # the scenario's time was remapped (a timeline released) or a fault added: ticks
                    # made before go again
                    key = (src._key(), self.faults.frame_faults_key())
                    self._made = clock.truncate(sent + 1)
                if self._made < sent:
                    # the clock ran past what was made (this thread was starved or stopped): go on
                    # from a little ahead of it, the clicks in between latched
                    at = sent + 2
                    self._made = clock.resume_at(at, src.buttons_down(self._made, at))
                self._make_ahead(sent + native_clock.LEAD_TICKS)
                if last is not None and self._made > last:
                    clock.set_end(last + 1)
                    if clock.stats()["ended"]:
                        break
                with self._lock:
                    self._sync_native()
                src.prepare()
                time.sleep(native_clock.FEED_PERIOD_S)   # not stop.wait: an Event wait costs ~10x a sleep per wake
        finally:
            clock.stop()
            self._clock_thread.join(timeout=self.join_timeout_s)

    def _make_ahead(self, end: int) -> None:
        """Make ticks ``_made`` … ``end`` − 1 (or up to the scenario's last) into the clock's ring."""
        clock, src = self._native, self.source
        last = src._last_tick()
        if last is not None:
            end = min(end, last + 1)
        while self._made < end:
            k = self._made
            src.k = k
            run = src.clean_run(k, end)
            if run is not None:
                # no fault to apply: the block's bytes as they are, in one call
                frames, buttons, frame_len = run
                n = clock.push_block(k, frames, frame_len, buttons, src.first_sequence + k)
                src.frames_encoded += n
                self._made = src.k = k + n
                if n < len(buttons):
                    return
                continue
            parts = src.made(k)
            if parts is None:
                ok = clock.push(k, b"", -1, src.buttons_at(k), False, -1)
            else:
                garbage, data, whole = parts
                ok = clock.push(k, garbage + data, len(garbage), src.buttons_at(k), whole,
                                (src.first_sequence + k) & 0xFFFFFFFF)
            if not ok:
                return      # the clock moved on meanwhile: the next turn finds where
            self._made = src.k = k + 1

    def _sync_native(self) -> None:
        """The clock's counters and logs into this object's and the source's."""
        clock = self._native
        if clock is None:
            return
        if self.source.skip_log is not None:
            self.source.skip_log.extend(clock.drain_skip_log())
        if self.write_log is not None:
            self.write_log.extend((t, seq, 1) for t, seq in clock.drain_write_log())
        st = clock.stats()
        self.source.ticks_skipped = st["ticks_skipped"]
        self.frames_written, self.frames_dropped = st["frames_written"], st["frames_dropped"]
        self.bytes_written, self.write_blocked, self.max_late_ns = st["bytes_written"], st["write_blocked"], st["max_late_ns"]
        self._native_ticks = st["emitted"]

    # -- the Python clock ----------------------------------------------------------------------
    def _run_python_clock(self) -> None:
        src = self.source
        stop = self._stop
        while not stop.is_set() and not src.finished:
            now = time.monotonic_ns()
            # how late this turn came after its due tick: the simulator's own starvation, told
            # apart from a reader that does not drain the pty (write_blocked)
            late = now - src.next_due_ns()
            if late > self.max_late_ns:
                self.max_late_ns = late
            if self._plan:
                self._run_actions(now)
            chunks = src.due(now)
            if chunks:
                self._write(chunks, src.last_sequences)
            elif self._pending:
                with self._lock:
                    if self._master is not None:
                        self._flush_pending()
            src.prepare()   # the next ticks' work, in this tick's idle time
            sleep_until_due(stop, src.next_due_ns())

    def _write(self, chunks: list[bytes], seqs: list[int]) -> None:
        """Queue chunks and write what the pty takes. Unwritten bytes wait (up to ``backlog_s`` of
        frames, oldest dropped beyond that), as a real USB serial path buffers far more than a
        pty's 4 KB: a reader stalled for a few tens of ms must not lose frames on a clean link."""
        with self._lock:
            if self._master is None:
                self.frames_dropped += len(chunks)
                return
            if not self._pending and len(chunks) == 1 and self.write_log is None:
                if self._write_one(chunks[0]):
                    return
            self._pending.extend(zip(chunks, seqs))
            self._pending_bytes += sum(map(len, chunks))
            while self._pending_bytes > self._backlog_max and len(self._pending) > 1:
                # never drop a chunk already partly written: that would cut a frame in two
                i = 1 if self._pending_off else 0
                chunk, _ = self._pending[i]
                del self._pending[i]
                self._pending_bytes -= len(chunk)
                self.frames_dropped += 1
            self._flush_pending()

    def _write_one(self, chunk: bytes) -> bool:
        """The common case, a tick's frame and nothing waiting: one write. False (nothing written)
        when the pty does not take it whole, for the queue to handle."""
        try:
            n = os.write(self._master, chunk)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self.frames_dropped += 1    # the port is going away: the frame is gone with it
            return True
        self.bytes_written += n
        if n == len(chunk):
            self.frames_written += 1
            return True
        self._pending.append((chunk, -1))
        self._pending_off = n
        self._pending_bytes += len(chunk) - n
        return True

    def _flush_pending(self) -> None:
        if not self._pending:
            return
        data = b"".join(c for c, _ in self._pending)[self._pending_off:]
        # stamped when the write began: a reader on the other core may have the bytes before it returns
        now = time.monotonic_ns()
        try:
            n = os.write(self._master, data)
        except (BlockingIOError, InterruptedError):
            self.write_blocked += 1
            return
        except OSError:
            return
        self.bytes_written += n
        self._pending_bytes -= n
        done = []
        left = n + self._pending_off
        while self._pending and len(self._pending[0][0]) <= left:
            chunk, seq = self._pending.popleft()
            left -= len(chunk)
            done.append(seq)
        self._pending_off = left
        self.frames_written += len(done)
        if self.write_log is not None and done:
            for seq in done:
                if seq >= 0:
                    self.write_log.append((now, seq, 1))

    @property
    def ticks(self) -> int:
        """Ticks the device's clock has passed (sent or skipped)."""
        if self._native is not None:
            return self._native.stats()["emitted"]
        return self._native_ticks if self.clock_kind == "native" else self.source.k

    def skip_log(self) -> list | None:
        """The source's skip log, with what the native clock skipped up to now."""
        with self._lock:
            self._sync_native()
        return self.source.skip_log

    def stats(self) -> dict:
        with self._lock:
            self._sync_native()
        return {"frames_written": self.frames_written, "frames_dropped": self.frames_dropped,
                "bytes_written": self.bytes_written, "unplugs": self.unplugs, "pty_path": self.pty_path,
                "link": self.link, "frames_encoded": self.source.frames_encoded,
                "ticks": self.ticks, "clock": self.clock_kind,
                "ticks_skipped": self.source.ticks_skipped,
                "frames_suppressed": self.source.frames_suppressed,
                "priority": self.priority,
                "max_late_ms": round(self.max_late_ns / 1e6, 1), "write_blocked": self.write_blocked}
