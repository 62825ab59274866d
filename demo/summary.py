"""The demo's result object (``hapticalign.demo.run.run_demo``) as the text ``hapticalign demo`` prints:
truth and estimate of T_W_D (m, quaternion x, y, z, w, internal {W}), errors (mm, deg), σ, each
press, every method on the same presses, the links, the MCAP file and the restart check; and, when
a simulated device could not keep real time, what to do about it (``starvation``)."""
from __future__ import annotations

import json
import os

from hapticalign.demo.checks import format_checks
from hapticalign.sim_devices.xr_samples import MAX_AGE_S


def format_summary(r: dict) -> str:
    out = []
    add = out.append
    add(f"hapticalign demo: seed {r['seed']}, noise profile {r.get('noise')}, station {r['station']}, zenoh {r['endpoint']}")
    if "truth" in r:
        t = r["truth"]
        add(f"  truth     T_W_D  position {_fmt3(t['position_m'])} m  orientation {_fmt4(t['orientation_xyzw'])} (internal {{W}})")
    e = r.get("estimate")
    if e:
        add(f"  estimate  T_W_D  position {_fmt3(e['position_m'])} m  orientation {_fmt4(e['orientation_xyzw'])}"
            f"  ({e['method']}, {e['n_presses']} presses, received over zenoh)")
        add(f"  error     {e['position_error_mm']:.2f} mm, {e['rotation_error_deg']:.3f} deg"
            f"   (x y z: {_fmt3(e['position_error_xyz_mm'], 2)} mm)")
        add(f"  sigma     position {_fmt3(e['position_std_mm'], 2)} mm, rotation {_fmt3(e['rotation_std_deg'], 3)} deg (internal axes)")
    o = r.get("oracle")
    if o:
        add(f"  oracle    {o['position_error_mm']:.2f} mm, {o['rotation_error_deg']:.3f} deg: what no method could beat on these "
            f"presses (a rigid fit with the user's true fingertip offset)")
    if r.get("presses"):
        add("  presses:")
        for p in r["presses"]:
            if p["accepted"]:
                res = "-" if p.get("residual_mm") is None else f"{p['residual_mm']:.2f} mm"
                add(f"    #{p['index']:<2} accepted  residual {res}{'  (outlier)' if p.get('outlier') else ''}")
            else:
                add(f"    #{p['index']:<2} rejected  {p['reason']}: {p['detail']}")
    if r.get("checks"):
        out.extend(format_checks(r["checks"], r.get("bump_at_check")))
    if r.get("methods"):
        add("  methods on the same captured presses:")
        for name, m in r["methods"].items():
            if m["ok"]:
                add(f"    {name:<14} {m['position_error_mm']:8.2f} mm  {m['rotation_error_deg']:7.3f} deg"
                    f"   sigma {_fmt3(m['position_std_mm'], 2)} mm")
            else:
                add(f"    {name:<14} unavailable: {m['error']}")
    if r.get("links"):
        k = r["links"]
        add(f"  links     pty: {k['touch_frames_written']} frames written, {k['touch_frames_dropped']} dropped unread "
            f"(mostly before the daemon opened the port), {k['daemon_lost_frames']} missing in the daemon's stream; "
            f"zenoh: {k['hmd_published']} HMD + {k['fingertip_published']} fingertip samples")
        add(f"  real time simulated Touch skipped {k.get('touch_ticks_skipped')} ticks (at most {k.get('touch_max_late_ms')} ms "
            f"late); simulated headset dropped {k.get('headset_dropped_late')} samples "
            f"it could not send in time")
    if r.get("starved"):
        add(f"  WARNING   {r['starved']}")
    if r.get("mcap"):
        rec = r.get("recording", {})
        add(f"  MCAP      {r['mcap']}  ({rec.get('messages')} messages on {len(rec.get('topics', {}))} topics, "
            f"{'complete' if rec.get('complete') else 'INCOMPLETE'})")
    if r.get("restart"):
        x = r["restart"]
        add(f"  restart   {'the stored calibration came back' if x.get('ok') else 'FAILED'}: restored in "
            f"{x.get('seconds')} s, age {x.get('age_s')} s, same pose: {x.get('same_pose')}")
    if r.get("scene_stats"):
        add(f"  scene     {json.dumps(r['scene_stats'])}")
    add(f"  {'OK' if r.get('ok') else 'FAILED'} in {r.get('elapsed_s')} s")
    if r.get("error"):
        add(f"  error: {r['error']}")
    return "\n".join(out)


def _fmt3(v, nd: int = 4) -> str:
    return "[" + " ".join("-" if x is None else f"{x:.{nd}f}" for x in v) + "]"


def _fmt4(v) -> str:
    return "[" + " ".join(f"{x:.4f}" for x in v) + "]"


# A simulated device that skipped more than this share of its samples did not keep real time.
STARVED_SHARE = 0.05


def starvation(stats: dict | None) -> str | None:
    """In words, which simulated device could not keep real time and by how much, with what to do;
    None when both kept it (from the scene's ``stats`` or ``done`` line)."""
    if not stats:
        return None
    out = []
    touch = stats.get("touch") or {}
    ticks, skipped = touch.get("ticks") or 0, touch.get("ticks_skipped") or 0
    if ticks and skipped / ticks > STARVED_SHARE:
        out.append(f"the simulated Touch skipped {skipped} of {ticks} ticks ({100 * skipped / ticks:.0f} %, "
                   f"up to {touch.get('max_late_ms')} ms late)")
    xr = stats.get("headset") or {}
    sent = (xr.get("hmd") or 0) + (xr.get("fingertip") or 0)
    lost = xr.get("dropped_late") or 0
    if sent + lost and lost / (sent + lost) > STARVED_SHARE:
        out.append(f"the simulated headset lost {lost} of {sent + lost} samples ({100 * lost / (sent + lost):.0f} %) "
                   f"it could not send within {MAX_AGE_S * 1000:.0f} ms")
    if not out:
        return None
    load = os.getloadavg()[0]
    return (" and ".join(out) + f": this machine is too busy for a real-time scene (load {load:.1f} on "
            f"{os.cpu_count()} cores); stop the other work, or run the scene as root so its devices can "
            f"take priority, and run the demo again")
