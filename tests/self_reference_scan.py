"""Find test functions whose assertions may compare the project's output with the project's output
(docs/testing.md): an assertion (``assert a OP b``, ``np.allclose``/``assert_allclose``/... ) both
of whose sides call, or hold values computed by, hapticalign or a test helper that does. [INV]
marks a pair of names that look like a function and its inverse (encode/decode, to_/from_internal,
to_json/from_json ...). A heuristic: every hit still needs reading (most are counts and orderings).

    python3 tests/self_reference_scan.py tests > /tmp/self-ref.txt

Not collected by pytest (no test_ prefix).
"""
import ast, sys, pathlib, re
ROOT = pathlib.Path(sys.argv[1])
INV = [("encode", "decode"), ("to_internal", "from_internal"), ("to_json", "from_json"), ("pack", "unpack"),
       ("to_message", "from_message"), ("_message", "from_message"), ("write", "read"), ("as_", "from_"), ("dump", "load")]
res = []
for f in sorted(ROOT.glob("test_*.py")):
    tree = ast.parse(f.read_text())
    ours = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and (node.module.startswith("hapticalign") or node.module in ("frame_fixtures","estimator_fixtures","network_fixtures","daemon_scene","driver_support","physics")):
            for a in node.names:
                if node.module == "physics": continue
                ours.add(a.asname or a.name)
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("hapticalign"): ours.add((a.asname or a.name).split(".")[0])
    helpers = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("test_")}
    # a helper is ours if it calls ours (fixpoint)
    def names_in(node): return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
    changed = True
    while changed:
        changed = False
        for h, n in helpers.items():
            if h not in ours and names_in(n) & ours: ours.add(h); changed = True
    def ourcalls(node, tainted):
        out = set()
        for n in ast.walk(node):
            if isinstance(n, ast.Call):
                root = n.func
                while isinstance(root, (ast.Attribute, ast.Subscript, ast.Call)):
                    root = root.value if not isinstance(root, ast.Call) else root.func
                if isinstance(root, ast.Name) and (root.id in ours or root.id in tainted):
                    out.add(ast.unparse(n.func))
            if isinstance(n, ast.Name) and n.id in tainted: out.add("$" + n.id)
        return out
    for fn in ast.walk(tree):
        if not (isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_")): continue
        tainted = {a.arg for a in fn.args.args}  # fixtures: treat as ours (often sim output)
        origin = {}
        hits = []
        for n in ast.walk(fn):
            if isinstance(n, (ast.Assign, ast.AnnAssign)) and n.value is not None:
                oc = ourcalls(n.value, tainted)
                if oc:
                    tg = n.targets if isinstance(n, ast.Assign) else [n.target]
                    for t in tg:
                        for nm in ast.walk(t):
                            if isinstance(nm, ast.Name): tainted.add(nm.id); origin[nm.id] = oc
            if isinstance(n, ast.For):
                if ourcalls(n.iter, tainted):
                    for nm in ast.walk(n.target):
                        if isinstance(nm, ast.Name): tainted.add(nm.id)
        for n in ast.walk(fn):
            sides = None
            if isinstance(n, ast.Assert) and isinstance(n.test, ast.Compare) and any(isinstance(o, (ast.Eq, ast.Lt, ast.LtE, ast.Gt, ast.GtE)) for o in n.test.ops):
                sides = [n.test.left] + n.test.comparators
            elif isinstance(n, ast.Call):
                fname = ast.unparse(n.func)
                if re.search(r"(allclose|assert_allclose|array_equal|assert_array_almost_equal|isclose|approx|assert_pose_close)$", fname) and len(n.args) >= 2:
                    sides = n.args[:2]
            if not sides: continue
            cs = [ourcalls(s, tainted) for s in sides]
            if sum(1 for c in cs if c) >= 2:
                txt = ast.unparse(n)
                # expand origins
                allc = set().union(*cs)
                ex = set(allc)
                for c in allc:
                    if c.startswith("$"): ex |= origin.get(c[1:], set())
                inv = any(any(a in c for c in ex) and any(b in c for c in ex) for a, b in INV)
                hits.append((n.lineno, "INV" if inv else "ours", txt[:150]))
        if hits:
            res.append((f.name, fn.name, fn.lineno, hits))
for f, name, ln, hits in res:
    kinds = {h[1] for h in hits}
    print(f"{f}:{ln} {name} [{','.join(sorted(kinds))}] n={len(hits)}")
    for h in hits[:2]: print("     ", h[0], h[1], h[2])
print(len(res), "functions", file=sys.stderr)
