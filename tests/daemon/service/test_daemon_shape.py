"""The daemon's shell is a composition of small parts (issue 26), read statically with ``ast`` as
``test_layers`` reads the imports: no mixins, one place that replaces the current calibration, and a
station core that takes no callback into the shell."""
import ast
from support.paths import REPO

ROOT = REPO
DAEMON = ROOT / "daemon"


def _trees():
    for f in sorted(DAEMON.rglob("*.py")):
        yield f.relative_to(ROOT).as_posix(), ast.parse(f.read_text(encoding="utf-8"), str(f))


def test_no_mixins_and_no_class_of_three_or_more_bases():
    bad = [(path, n.name, len(n.bases)) for path, tree in _trees() for n in ast.walk(tree)
           if isinstance(n, ast.ClassDef) and (n.name.endswith("Mixin") or len(n.bases) >= 3)]
    assert bad == []


def test_the_current_calibration_is_replaced_in_one_place():
    """Every assignment to an attribute ``current`` in daemon/ is the one in ``CalibrationKeeper._set_current``."""
    where = []
    for path, tree in _trees():
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for fn in (n for n in ast.walk(cls) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))):
                for node in ast.walk(fn):
                    targets = (node.targets if isinstance(node, ast.Assign) else
                               [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
                    for t in targets:
                        for a in (x for x in ast.walk(t) if isinstance(x, ast.Attribute) and isinstance(x.ctx, ast.Store)):
                            if a.attr == "current":
                                where.append((path, cls.name, fn.name))
    assert sorted(set(where)) == [("daemon/calibration/keeper.py", "CalibrationKeeper", "_set_current")]
    assert len(where) == 1


def test_the_station_core_takes_its_estimator_and_nothing_that_calls_the_shell():
    tree = ast.parse((DAEMON / "core" / "station.py").read_text(encoding="utf-8"))
    core = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "StationCore")
    init = next(n for n in core.body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
    args = init.args
    assert [a.arg for a in args.posonlyargs + args.args] == ["self", "cfg", "estimate"]
    assert args.kwonlyargs == [] and args.vararg is None and args.kwarg is None


def test_no_module_outside_the_tests_is_over_450_lines():
    """Small modules with one job: a module that outgrows 450 lines holds two."""
    big = []
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT)
        if rel.parts[0] in ("tests", "build", ".venv") or f.is_symlink() or any(p.is_symlink() for p in f.parents if ROOT in p.parents):
            continue
        n = len(f.read_text(encoding="utf-8").splitlines())
        if n > 450:
            big.append((rel.as_posix(), n))
    assert big == []
