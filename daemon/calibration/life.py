"""A calibration's life after its session: stored, restored at start, bound to the headset's world.

No threads: the daemon's worker calls it, as it calls the session. Times are wall-clock ns since
1970 (``unix_ns``) given by the caller.

World binding: a calibration belongs to the ``world_id`` the HMD samples carried when it was made
(the app's spatial-anchor id, or its XR session id where it has no anchor). Each HMD sample's
``world_id`` (None when it sends none) is fed to ``observe_world``:

* calibration bound to X, the headset says X: ``valid``;
* it says Y ≠ X: ``stale``: the XR app's origin moved (an app restart without its anchor), the
  pose must not be used as current; recalibrate, or let the app restore its anchor (X again makes
  it valid again);
* it says nothing (None) or nothing has come yet: ``unconfirmed`` for a restored calibration
  bound to a world (it is published once the world is confirmed), ``valid`` for a live one;
* a calibration made without a ``world_id`` is ``unbound``: published, never judged stale, and
  status says the app sends no world_id.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from hapticalign.core import Estimate
from hapticalign.daemon.calibration import store
from hapticalign.daemon.wire.payloads import StylusProjector

WORLD_STATES = ("none", "valid", "unbound", "unconfirmed", "stale")


@dataclass(frozen=True)
class CurrentCalibration:
    """The calibration the daemon holds as current, as one value: replaced whole, never changed in
    place, so a reader on another thread (the stylus projection on the reader's, a query on zenoh's)
    sees one consistent state without the lock.

    ``estimate``: the last final Estimate (a session's, restored or refined), None before any or
    after a reset; ``message``: the last base_pose message that may be given out (a session's interim
    ones too), None while the calibration's world does not allow it; ``projector``: the stylus
    projection through ``estimate``, None while it may not be used; ``world``: the calibration's
    world state (``WORLD_STATES``), kept true as the headset's world changes."""

    estimate: Estimate | None = None
    message: dict | None = None
    projector: StylusProjector | None = None
    world: str = "none"


class CalibrationLife:
    """The current calibration's provenance and world state for one station, and its file."""

    def __init__(self, state_dir: str | Path, station: str):
        self.state_dir = Path(state_dir)
        self.station = station
        self.record: dict | None = None     # the stored / last saved record
        self.restored = False               # the current calibration came from the file at start
        self.current_world_id: str | None = None
        self.store_warning: str | None = None
        self.saved_path: str | None = None

    # ------------------------------------------------------------------ file
    def restore(self) -> Estimate | None:
        """Load the stored calibration (at start); its Estimate, or None (``store_warning`` says
        why when a file was there but is damaged or foreign)."""
        found = store.load(self.state_dir, station=self.station)
        self.store_warning = found.warning
        if found.record is None:
            return None
        self.record, self.restored = found.record, True
        self.saved_path = str(self.state_dir / store.FILENAME)
        return store.estimate_from_record(found.record)

    def finished(self, est: Estimate, **fields) -> None:
        """A session's final estimate: the current calibration, bound to the world now seen
        (``fields``: the keyword arguments of ``calibration_store.make_record`` except world_id).
        ``save()`` then stores it."""
        self.record = store.make_record(est, world_id=self.current_world_id, **fields)
        self.restored = False
        self.saved_path = None

    def refined(self, est: Estimate, *, reference: Estimate, check_presses, n_presses: int, unix_time_ns: int) -> None:
        """The calibration refined by check presses (daemon/calibration/check_refine.py): the same session,
        world, user, provenance and time (``age_s`` stays the session's age; ``unix_time_ns`` is
        used only when there was no record), the new pose, ``reference`` kept for the drift watch."""
        rec = self.record or {}
        self.record = store.make_record(
            est, station=rec.get("station", self.station), session_id=rec.get("session_id", ""),
            mcap_path=rec.get("mcap_path"), world_convention=rec.get("world_convention", "openxr"),
            world_id=rec.get("world_id"), user=rec.get("user"), unix_time_ns=int(rec.get("unix_time_ns", unix_time_ns)),
            model_sha256=rec.get("model_sha256"), n_presses=n_presses, reference=reference, check_presses=check_presses,
            session_presses=rec.get("session_presses"), offset_prior=rec.get("offset_prior"))
        self.saved_path = None

    def reference(self) -> Estimate | None:
        """The pose the drift watch keeps as its reference (``calibration_store.reference_from_record``)."""
        return None if self.record is None else store.reference_from_record(self.record)

    def save(self) -> None:
        """Store the current calibration. OSError when the file cannot be written; the calibration
        is current all the same."""
        if self.record is not None:
            self.saved_path = str(store.save(self.state_dir, self.record))

    def forget(self) -> None:
        """The calibration was reset: nothing current, and nothing to restore at the next start (the
        file is moved aside to ``calibration.reset.json``, for the record)."""
        self.record, self.restored, self.saved_path = None, False, None
        try:
            os.replace(self.state_dir / store.FILENAME, self.state_dir / "calibration.reset.json")
        except OSError:
            pass   # none stored (or not writable: then it comes back at the next start, as status will show)

    # ------------------------------------------------------------------ world
    @property
    def bound_world_id(self) -> str | None:
        return None if self.record is None else self.record.get("world_id")

    def world_state(self) -> str:
        if self.record is None:
            return "none"
        bound = self.bound_world_id
        if bound is None:
            return "unbound"
        if self.current_world_id is None:
            return "unconfirmed" if self.restored else "valid"
        return "valid" if self.current_world_id == bound else "stale"

    def usable(self) -> bool:
        """The calibration may be published and used as current."""
        return self.world_state() in ("valid", "unbound")

    def observe_world(self, world_id: str | None) -> bool:
        """One HMD sample's ``world_id``; True when ``usable()`` changed with it."""
        if world_id is None or world_id == self.current_world_id:
            return False   # a sample without one says nothing new about the world
        before = self.usable()
        self.current_world_id = world_id
        return self.usable() != before

    # ------------------------------------------------------------------ status
    def age_s(self, unix_ns: int) -> float | None:
        if self.record is None:
            return None
        return round((int(unix_ns) - int(self.record["unix_time_ns"])) * 1e-9, 3)

    def guidance(self) -> str:
        state = self.world_state()
        if state == "stale":
            return (f"the headset's world changed (world_id {self.current_world_id!r}, calibrated in "
                    f"{self.bound_world_id!r}): the stored pose is stale; recalibrate, or have the XR app "
                    "restore its spatial anchor")
        if state == "unconfirmed":
            return (f"restored calibration made in world {self.bound_world_id!r}: waiting for HMD samples "
                    "carrying a world_id to confirm it")
        if state == "unbound":
            return "the calibration is bound to no world (the XR app sends no world_id): an app restart cannot be detected"
        return ""

    def status_json(self, unix_ns: int) -> dict:
        """The status message's ``calibration`` object (docs/zenoh-api.md)."""
        rec = self.record or {}
        return {
            "restored": self.restored,
            "age_s": self.age_s(unix_ns),
            "stale": self.world_state() == "stale",
            "world": self.world_state(),
            "world_id": rec.get("world_id"),
            "current_world_id": self.current_world_id,
            "user": rec.get("user"),
            "session_id": rec.get("session_id"),
            "refined_by_checks": int(rec.get("refined_by_checks") or 0),
            "unix_time_ns": rec.get("unix_time_ns"),
            "file": self.saved_path,
            "store_warning": self.store_warning,
            "guidance": self.guidance(),
        }

    def message_fields(self, unix_ns: int) -> dict:
        """The fields a base_pose message of this calibration adds (docs/zenoh-api.md)."""
        rec = self.record or {}
        return {"restored": self.restored, "age_s": self.age_s(unix_ns), "stale": self.world_state() == "stale",
                "world_id": rec.get("world_id"), "user": rec.get("user"),
                "refined_by_checks": int(rec.get("refined_by_checks") or 0)}
