"""The layering of the parts, read statically from every module's imports (ast, nothing imported).

The layering, written out here by hand (DEVELOPERS.md, "Layering"): core (the ``hapticalign/``
package's own modules) at the bottom; drivers and models on it, side by side; the daemon on
those; the gateway on the daemon; the simulator beside the gateway, on the daemon; the demo and
the benchmarks on top. A part may import only the parts listed under it below. Two rules:

(a) no import inside a function crosses parts, except in the CLI dispatcher's modules
    (``hapticalign/cli.py`` and the command modules it loads lazily whose file name is ``cli.py``
    or ``*_cli.py``): they only parse arguments and hand over, and importing late there keeps
    ``hapticalign <command> --help`` quick and free of what other commands need;
(b) no import, at any level, goes up the layering (e.g. drivers importing daemon).
"""
import ast
import re
from pathlib import Path

import pytest
from support.paths import REPO

ROOT = REPO

# part -> the parts it may import (besides itself). The specification, not read from the code.
MAY_IMPORT = {
    "core": set(),
    "drivers": {"core"},
    "models": {"core"},
    "daemon": {"core", "drivers", "models"},
    "gateway": {"core", "drivers", "models", "daemon"},
    "sim_devices": {"core", "drivers", "models", "daemon"},
    "demo": {"core", "drivers", "models", "daemon", "sim_devices"},
    "collect": {"core", "drivers", "models", "daemon", "sim_devices"},
    "bench": {"core", "drivers", "models", "daemon", "gateway", "sim_devices"},
}

# daemon/'s rooms -> the rooms they may import (besides themselves): what crosses the edges (wire:
# payloads, configuration) at the bottom, the station's rules on it, a calibration's life on the
# rules, replay beside it, the process on all three, the operator's commands on top.
DAEMON_ROOMS_MAY_IMPORT = {
    "wire": set(),
    "core": {"wire"},
    "calibration": {"wire", "core"},
    # replay re-runs a calibration's check presses through the daemon's own drift watch and refiner
    # (calibration.check_judge), so a replayed check press is judged by the code that judged it
    "replay": {"wire", "core", "calibration"},
    "service": {"wire", "core", "calibration"},
    "operator": {"wire", "core", "calibration", "service"},
}

# (file, imported module): known violations, each owned by work in progress elsewhere, to remove
# as that work lands. Nothing else may be added here.
ALLOWED: set[tuple[str, str]] = set()


def _parts() -> list[str]:
    """The parts: every committed link hapticalign/<part> -> ../<part>."""
    return sorted(p.name for p in (ROOT / "hapticalign").iterdir() if p.is_symlink())


def _modules():
    """(path relative to ROOT, part, dotted module name) of every module of the package."""
    core = [ROOT / "hapticalign"]  # its own modules and real subpackages (e.g. recording/), not the links
    core_files = [*core[0].glob("*.py"), *(f for d in core[0].iterdir() if d.is_dir() and not d.is_symlink()
                                              for f in d.rglob("*.py"))]
    for f in sorted(core_files):
        rel = f.relative_to(ROOT)
        dotted = list(rel.with_suffix("").parts)
        yield rel.as_posix(), "core", ".".join(dotted[:-1] if dotted[-1] == "__init__" else dotted)
    for part in _parts():
        for f in sorted((ROOT / part).rglob("*.py")):
            rel = f.relative_to(ROOT)
            dotted = ["hapticalign", *rel.with_suffix("").parts]
            if dotted[-1] == "__init__":
                dotted.pop()
            yield rel.as_posix(), part, ".".join(dotted)


def _part_of(module: str, parts) -> str:
    seg = module.split(".")
    return seg[1] if len(seg) > 1 and seg[1] in parts else "core"


def _imports(path: Path, dotted: str):
    """(imported hapticalign module, line, inside a function) for every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = dotted if path.name == "__init__.py" else dotted.rpartition(".")[0]

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            names = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                names = [base]
            for name in names:
                if name == "hapticalign" or name.startswith("hapticalign."):
                    yield name, child.lineno, in_function
            yield from visit(child, inner)

    yield from visit(tree, False)


def _dispatcher_modules() -> set[str]:
    """hapticalign/cli.py and the ``cli``/``*_cli`` modules its COMMANDS table names."""
    tree = ast.parse((ROOT / "hapticalign" / "cli.py").read_text(encoding="utf-8"))
    (table,) = [n.value for n in tree.body if isinstance(n, ast.AnnAssign) and getattr(n.target, "id", "") == "COMMANDS"]
    commands = ast.literal_eval(table)
    modules = []
    for entry in commands.values():
        modules += [m for m, _ in entry.values()] if isinstance(entry, dict) else [entry[0]]
    return {"hapticalign.cli"} | {m for m in modules if re.search(r"(^|_)cli$", m.rsplit(".", 1)[1])}


def _violations():
    """(file, imported module, "file:line: module: why") for every breach, allowed or not."""
    parts = _parts()
    dispatcher = _dispatcher_modules()
    out = []
    for rel, part, dotted in _modules():
        for target, line, in_function in _imports(ROOT / rel, dotted):
            tpart = _part_of(target, parts)
            if tpart == part:
                continue
            why = None
            if tpart not in MAY_IMPORT.get(part, set()):
                why = f"{part} may not import {tpart}"
            elif in_function and dotted not in dispatcher:
                why = "a function-level import across parts"
            if why:
                out.append((rel, target, f"{rel}:{line}: {target}: {why}"))
    return out


def test_every_part_has_a_place_in_the_layering():
    parts = _parts()
    assert {"daemon", "drivers", "models", "sim_devices", "bench", "gateway", "demo", "collect"} <= set(parts)
    for part in parts:
        assert (ROOT / "hapticalign" / part).resolve() == (ROOT / part).resolve(), part
        assert part in MAY_IMPORT, f"new part {part!r}: give it its row in MAY_IMPORT (and DEVELOPERS.md)"


def test_the_layering_is_acyclic():
    """The table itself: a part below may never import one above (a cycle would read as both)."""
    for part, below in MAY_IMPORT.items():
        for other in below:
            assert part not in MAY_IMPORT[other], (part, other)


def test_no_import_goes_up_the_layering_nor_hides_in_a_function_across_parts():
    bad = [text for rel, target, text in _violations() if (rel, target) not in ALLOWED]
    assert not bad, "\n" + "\n".join(bad)


def test_the_allow_list_holds_only_what_is_still_there():
    """An entry that no longer breaks a rule must go, so the list only ever shrinks."""
    stale = sorted(ALLOWED - {(rel, target) for rel, target, _ in _violations()})
    assert not stale, stale


@pytest.mark.parametrize("source, expected", [
    ("def f():\n    from hapticalign.daemon import payloads\n", [("hapticalign.daemon", True)]),
    ("from hapticalign.core import Pose\nclass C:\n    import hapticalign.errors\n",
     [("hapticalign.core", False), ("hapticalign.errors", False)]),
    ("from . import vectors\nfrom ..errors import ConfigError\n", [("hapticalign.drivers", False), ("hapticalign.errors", False)]),
    ("import numpy\ntry:\n    import hapticalign.models\nexcept ImportError:\n    pass\n", [("hapticalign.models", False)]),
])
def test_the_reader_sees_every_kind_of_import(tmp_path, source, expected):
    f = tmp_path / "m.py"
    f.write_text(source)
    assert [(m, fn) for m, _, fn in _imports(f, "hapticalign.drivers.m")] == expected


# Where __file__ may still be read: not package data, but the checkout's own docs/ folder, which
# `bench accuracy` regenerates in place (a wheel has no docs/ to find).
FILE_PATHS_ALLOWED = {"bench/accuracy.py": 1}


def test_package_data_is_found_with_importlib_resources_not_file_paths():
    uses = {}
    for rel, _, _ in _modules():
        tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
        n = sum(isinstance(node, ast.Name) and node.id == "__file__" for node in ast.walk(tree))
        if n:
            uses[rel] = n
    assert uses == FILE_PATHS_ALLOWED


def _imported_modules(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_no_test_module_imports_another_and_shared_helpers_live_in_support():
    """A test module is what pytest runs, never a library: what two tests share lives in
    ``tests/support/`` (one place to find it, and a test file can move room without breaking
    another)."""
    tests = ROOT / "tests"
    offenders = []
    for path in sorted(tests.rglob("*.py")):
        for mod in _imported_modules(path):
            last = mod.split(".")[-1]
            if last.startswith("test_") or mod.startswith("tests.test_"):
                offenders.append(f"{path.relative_to(ROOT)} imports {mod}")
    assert not offenders, "\n".join(offenders)
    assert (tests / "conftest.py").is_file() and (tests / "support" / "__init__.py").is_file()


def test_every_daemon_module_lives_in_a_room_of_the_layering():
    loose = sorted(p.name for p in (ROOT / "daemon").glob("*.py") if p.name != "__init__.py")
    assert not loose, f"daemon modules outside a room: {loose}"
    rooms = sorted(p.name for p in (ROOT / "daemon").iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(DAEMON_ROOMS_MAY_IMPORT), rooms
    for room, below in DAEMON_ROOMS_MAY_IMPORT.items():
        for other in below:
            assert room not in DAEMON_ROOMS_MAY_IMPORT[other], (room, other)


def test_no_import_goes_up_the_daemons_rooms():
    dispatcher = _dispatcher_modules()
    bad = []
    for rel, part, dotted in _modules():
        if part != "daemon" or dotted.count(".") < 3:
            continue
        room = dotted.split(".")[2]
        for target, line, in_function in _imports(ROOT / rel, dotted):
            seg = target.split(".")
            if seg[:2] != ["hapticalign", "daemon"] or len(seg) < 3 or seg[2] == room:
                continue
            if seg[2] not in DAEMON_ROOMS_MAY_IMPORT[room]:
                bad.append(f"{rel}:{line}: {target}: daemon.{room} may not import daemon.{seg[2]}")
            elif in_function and dotted not in dispatcher:
                bad.append(f"{rel}:{line}: {target}: a function-level import across rooms")
    assert not bad, "\n" + "\n".join(bad)
