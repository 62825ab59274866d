"""The wheel holds one import name: no bare `daemon` or `drivers` lands in site-packages."""
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_has_only_hapticalign_top_level(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path)],
        check=True,
        cwd=tmp_path,
    )
    (wheel,) = tmp_path.glob("hapticalign-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"hapticalign"}, top
    for part in ("daemon", "drivers", "models", "sim_devices", "bench"):
        assert f"hapticalign/{part}/__init__.py" in names


def test_cli_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "hapticalign", "--help"], capture_output=True, text=True, check=True)
    assert "estimate" in out.stdout
