"""The wheel holds one import name: no bare `daemon` or `drivers` lands in site-packages."""
import subprocess
import sys
import zipfile
from support.paths import REPO

ROOT = REPO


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
    for part in ("daemon", "drivers", "models", "sim_devices", "bench", "gateway", "demo"):
        assert f"hapticalign/{part}/__init__.py" in names


# The commands README.md and docs/ tell users to run, written out here (not read from cli.COMMANDS).
DOCUMENTED_COMMANDS = (
    "estimate", "dataset build", "train", "export", "device monitor", "daemon", "config check", "config defaults",
    "bench estimators", "bench accuracy", "bench network", "bench latency", "bench drivers", "bench recorder", "bench soak",
    "bench daemon", "bench drift", "bench grip", "bench sim", "sim touch", "sim xr", "sim scene", "sim sessions", "sim replay", "demo", "replay", "collect",
    "status", "cmd", "keys", "recording repair", "gateway ws",
)


def test_cli_help_lists_every_documented_command_with_its_summary():
    import re

    out = subprocess.run([sys.executable, "-m", "hapticalign", "--help"], capture_output=True, text=True, check=True)
    listed = {m.group(1).strip() for m in re.finditer(r"^  (\S+(?: \S+)?)\s{2,}\S.*$", out.stdout.split("commands:")[1], re.M)}
    assert listed == set(DOCUMENTED_COMMANDS), (set(DOCUMENTED_COMMANDS) ^ listed)
    assert set(DOCUMENTED_COMMANDS) == {label for label, _ in _command_rows()}


def _command_rows():
    from hapticalign.cli import COMMANDS

    for name, entry in COMMANDS.items():
        if isinstance(entry, dict):
            for sub, (module, _) in entry.items():
                yield f"{name} {sub}", module
        else:
            yield name, entry[0]


def test_every_command_row_has_a_module_with_the_interface():
    import importlib

    for label, module_name in _command_rows():
        module = importlib.import_module(module_name)
        assert callable(getattr(module, "add_arguments", None)), label
        assert callable(getattr(module, "run", None)), label


def test_runtime_commands_never_import_torch():
    """The daemon's runtime path runs ONNX with onnxruntime; torch is for training only."""
    code = (
        "import sys, importlib\n"
        "for m in ['hapticalign.daemon.service.cli', 'hapticalign.daemon.service.daemon', 'hapticalign.models.estimate_cli',"
        " 'hapticalign.models.network.runtime', 'hapticalign.drivers']:\n"
        "    importlib.import_module(m)\n"
        "assert 'torch' not in sys.modules, [k for k in sys.modules if k.startswith('torch')][:3]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
