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
        "for m in ['hapticalign.daemon.cli', 'hapticalign.daemon.service', 'hapticalign.models.estimate_cli',"
        " 'hapticalign.models.network.runtime', 'hapticalign.drivers']:\n"
        "    importlib.import_module(m)\n"
        "assert 'torch' not in sys.modules, [k for k in sys.modules if k.startswith('torch')][:3]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
