"""The daemon's side of session recording: a queue and one writer thread in front of SessionRecorder.

The device reader thread and the zenoh callbacks only append to a queue (never wait on a file,
a lock held by a flush or a full disk); the writer thread encodes and writes. Between sessions the
writer keeps the last ``pre_roll_s`` of the stream topics; ``open()`` starts a file with that
pre-roll, ``close()`` finishes it (summary and index). Order is kept: whatever was logged before
``open()`` is pre-roll, whatever after goes to the new file. A recorder that cannot be created or
written turns into ``status()["ok"] = False`` with the reason; the daemon goes on without it.
"""
from __future__ import annotations

import logging
import threading
from collections import deque
from pathlib import Path
from typing import Callable

from hapticalign.recording.writer import SessionRecorder
from hapticalign.threads import named_thread

log = logging.getLogger("hapticalign.daemon")

# Stop queueing (and count the loss) rather than grow without bound if the disk stalls.
MAX_QUEUE = 200_000
POLL_S = 0.05
PREROLL_FLUSH_EVERY = 500


class RecordingPipe:
    """``log()`` / ``pose()`` from any thread; ``open()`` / ``close()`` from the session worker.

    ``schemas`` maps topic -> schema name for ``SessionRecorder.write``; ``encoders`` maps a
    topic to a function turning the logged object into its JSON dict, or into that dict already
    encoded as compact JSON bytes (run on the writer thread, so the caller's thread does not pay for it).
    """

    def __init__(self, *, schemas: dict[str, str], preroll_topics, pre_roll_s: float, flush_interval_s: float,
                 enabled: bool = True, factory: Callable | None = None, encoders: dict | None = None,
                 prepare: dict | None = None):
        self.schemas = schemas
        self.preroll_topics = frozenset(preroll_topics)
        self.pre_roll_ns = int(pre_roll_s * 1e9)
        self.flush_interval_s = flush_interval_s
        self.enabled = enabled
        self._factory = factory
        self._encoders = encoders or {}
        # topic -> callable(list of objects): run once per drained batch, before any is encoded
        self._prepare = prepare or {}
        self._q: deque = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._preroll: deque = deque()
        self._rec = None
        self._rec_write = None
        self._recording = False          # as seen by producers: a file is (being) opened
        self._in_hand = 0                # taken off the queue by the writer, not yet written
        self._state = {"enabled": enabled, "path": None, "ok": True, "error": None, "files": 0,
                       "messages": 0, "dropped": 0}
        self._lock = threading.Lock()
        self._thread = named_thread(self._run, "hapticalign-recorder", "ha-recorder")
        self._thread.start()

    # ------------------------------------------------------------------ producers
    def log(self, topic: str, obj, t_ns: int) -> None:
        if not self.enabled:
            return
        if not self._recording and (self.pre_roll_ns <= 0 or topic not in self.preroll_topics):
            return
        if len(self._q) >= MAX_QUEUE:
            self._state["dropped"] += 1
            return
        # No wake-up per message (an Event.set costs as much as the rest of this call): the writer
        # polls every POLL_S; only open/close wake it at once.
        self._q.append(("msg", topic, obj, int(t_ns)))

    def pose(self, topic: str, pose, parent: str, child: str, t_ns: int) -> None:
        if self.enabled and self._recording:
            self._q.append(("pose", topic, pose, parent, child, int(t_ns)))

    def open(self, path: Path, metadata: dict) -> None:
        if not self.enabled:
            return
        self._recording = True
        self._q.append(("open", Path(path), metadata))
        self._wake.set()

    def close(self, reason: str) -> None:
        if not self.enabled:
            return
        self._recording = False
        self._q.append(("close", reason))
        self._wake.set()

    def status(self) -> dict:
        with self._lock:
            return dict(self._state, queued=len(self._q) + self._in_hand)

    def stop(self, timeout: float = 5.0) -> None:
        """Write what is queued, finish the open file, end the thread."""
        self.close("daemon stopped")
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout)

    # ------------------------------------------------------------------ the writer thread
    def _run(self) -> None:
        while True:
            self._wake.wait(POLL_S)
            self._wake.clear()
            while self._q:
                batch = [self._q.popleft() for _ in range(len(self._q))]
                self._in_hand = len(batch)
                self._prepare_batch(batch)
                for item in batch:
                    try:
                        self._handle(item)
                    except Exception as exc:  # never let one bad message end recording for good
                        self._failed(f"{item[0]} {item[1] if len(item) > 1 else ''}: {exc}")
                    self._in_hand -= 1
            if self._stop.is_set() and not self._q:
                break

    def _prepare_batch(self, batch: list) -> None:
        for topic, prepare in self._prepare.items():
            objs = [item[2] for item in batch if item[0] == "msg" and item[1] == topic]
            if objs:
                try:
                    prepare(objs)
                except Exception as exc:  # the encoder then does the work one by one
                    log.warning("recording: preparing %s failed: %s", topic, exc)

    def _handle(self, item) -> None:
        kind = item[0]
        if kind == "msg":
            _, topic, obj, t = item
            if self._rec is None:
                self._preroll.append((topic, obj, t))
                cut = t - self.pre_roll_ns
                while self._preroll and self._preroll[0][2] < cut:
                    self._preroll.popleft()
            else:
                self._write(topic, obj, t)
        elif kind == "pose":
            if self._rec is not None:
                _, topic, pose, parent, child, t = item
                self._rec.write_pose(topic, pose, parent_frame=parent, child_frame=child, time_ns=t)
        elif kind == "open":
            self._finish("new session")
            _, path, metadata = item
            try:
                factory = self._factory or SessionRecorder
                self._rec = factory(path, metadata, flush_interval_s=self.flush_interval_s)
            except Exception as exc:
                with self._lock:
                    self._state.update(ok=False, error=f"cannot record to {path}: {exc}", path=None)
                log.error("recording disabled for this session: %s", exc)
                self._preroll.clear()
                return
            # looked up once: a wrapping recorder (salvage) forwards attributes through __getattr__
            self._rec_write = self._rec.write
            with self._lock:
                self._state.update(ok=True, error=None, path=str(path), files=self._state["files"] + 1)
            backlog, self._preroll = self._preroll, deque()
            flush = getattr(self._rec, "flush", None)
            for k, (topic, obj, t) in enumerate(backlog, 1):
                self._write(topic, obj, t)
                # The pre-roll lands in one burst: flush it in slices so a disk that fills up
                # (or a crash) early in the session still leaves whole chunks of it behind.
                if flush is not None and k % PREROLL_FLUSH_EVERY == 0:
                    try:
                        flush()
                    except Exception as exc:
                        self._failed(str(exc))
                        break
        elif kind == "close":
            self._finish(item[1])

    def _write(self, topic: str, obj, t: int) -> None:
        enc = self._encoders.get(topic)
        msg = enc(obj) if enc is not None else obj
        try:
            self._rec_write(topic, msg, t, schema=self.schemas[topic])
            self._state["messages"] += 1
        except Exception as exc:
            self._failed(str(exc))

    def _finish(self, reason: str) -> None:
        rec, self._rec = self._rec, None
        if rec is None:
            return
        try:
            rec.close()
            log.info("session recording closed (%s): %s", reason, self._state.get("path"))
        except Exception as exc:
            self._failed(f"closing the recording failed: {exc}")

    def _failed(self, text: str) -> None:
        with self._lock:
            first = self._state["ok"]
            self._state.update(ok=False, error=text)
        if first:
            log.error("recording failed; calibration goes on without it: %s", text)
