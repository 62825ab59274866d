"""Find test functions whose assertions may compare the project's output with the project's output
(docs/testing.md): an assertion (``assert a OP b``, ``np.allclose``/``assert_allclose``/... ) both
of whose sides call, or hold values computed by, hapticalign or a test helper that does. [INV]
marks a pair of names that look like a function and its inverse (encode/decode, to_/from_internal,
to_json/from_json ...). A heuristic: every hit still needs reading (most are counts and orderings).

    python3 tests/self_reference_scan.py tests > /tmp/self-ref.txt
    .venv/bin/python -m pytest --collect-only -q tests | grep :: > /tmp/collected.txt
    python3 tests/self_reference_scan.py tests --classify /tmp/collected.txt   # the four classes

``--classify`` sorts every test function into issue 20's classes, weighted by its collected
(parametrised) count: empty or cannot fail (no assertion that can fire, or only a tautology such as
``(rc, ok) in ((0, True), (1, False))``); self-referential, the round trips and sibling checks kept
as guards (GUARDS, read by hand); outside (an expected value written by hand, a float or a vector,
or a reference from outside software or a plain-numpy helper); behaviour, the rest.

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
        if isinstance(node, ast.ImportFrom) and node.module and (node.module.startswith("hapticalign") or node.module in ("support.frames","support.estimators","support.network","support.daemon_scene","support.drivers","support.physics")):
            for a in node.names:
                if node.module == "support.physics": continue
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


# -- --classify: the four classes over every collected test -------------------------------
# The round trips and sibling comparisons read and kept as refactoring guards (docs/testing.md),
# each beside an outside test of the same function. Read by hand: the scan cannot tell a guard from
# a count or an order.
GUARDS = {
    "test_outgoing_messages_match_their_schemas_and_round_trip", "test_stylus_projector_matches_the_general_conversion",
    "test_stylus_projector_from_a_decoded_states_wire_quaternion_and_matrix",
    "test_incoming_rotation_matches_the_conventions_module",
    "test_world_conversion_on_plain_floats_matches_the_numpy_and_scipy_path",
    "test_decoded_state_quat_matches_its_orientation_and_follows_a_given_one",
    "test_fill_quats_gives_each_state_its_own_scipy_quaternion_in_one_call",
    "test_recorded_orientation_is_scipys_quaternion_of_the_wire_matrix", "test_observe_to_host_is_observe_then_to_host",
    "test_pre_encoded_pose_messages_are_the_compact_json_of_the_foxglove_dicts",
    "test_round_trip_in_memory_with_schemas_sequences_and_metadata",
    "test_valid_vectors_decode_to_their_fields_and_encode_back", "test_pose_round_trip_through_the_wire_is_float32_exact_enough",
    "test_decoded_state_behaves_like_a_stylus_state", "test_unity_and_openxr_inputs_give_the_same_physical_pose",
    "test_inverse_reproduces_every_sampled_pose", "test_target_then_decode_gives_back_the_truth",
    "test_fisher_bound_orders_and_matches_the_estimator_on_white_noise",
    "test_golden_session_replays_to_its_expected_output", "test_replay_reproduces_each_recorded_decision",
    "test_sim_replay_drives_an_unmodified_daemon_to_the_offline_result",
    "test_simulated_recordings_give_the_simulators_training_set",
    "test_latency_is_visible_in_measured_fingertips", "test_noise_free_presses_measure_the_truth_exactly",
    "test_subset_chi2_from_one_fit_equals_each_subset_fitted_alone",
}
# What makes an expected value an outside one: outside software or a reference written in plain
# numpy in the tests (helper modules that import no hapticalign), the wire layout rebuilt by hand.
OUTSIDE_NAMES = {"struct", "frames", "internal_from_app", "world_point_to_internal", "quat_matrix",
                 "accepted_presses", "assert_pose_explains_presses", "press_residuals_mm", "base_pose_internal",
                 "touch_urdf", "gimbal_centre_D", "DOCKED_READING_MM", "tomllib", "jsonschema", "Draft202012Validator",
                 "validate", "make_reader", "hashlib", "crc32", "OFFICIAL", "official_schema", "WORKED", "CASES"}
ASSERTING = re.compile(r"(^assert|assert_\w*|raises|fail|check_\w*|expect\w*)$")


def _literal_number(node) -> bool:
    """A hand-written number other than 0/1 (or a vector of numbers) on one side; a time limit
    (took, elapsed, wall, timeout, ..._s) is a behaviour check, not an expected value."""
    if re.search(r"\b(took|elapsed\w*|wall\w*|timeout\w*|\w+_s)\b", ast.unparse(node)):
        return False
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, float) and n.value not in (0.0, 1.0):
            return True
        if isinstance(n, (ast.List, ast.Tuple)) and len(n.elts) >= 2 and all(
                isinstance(e, ast.Constant) and isinstance(e.value, (int, float)) and not isinstance(e.value, bool)
                or isinstance(e, ast.UnaryOp) and isinstance(e.operand, ast.Constant) for e in n.elts) and any(
                isinstance(e, ast.Constant) and isinstance(e.value, float) or isinstance(e, ast.UnaryOp) for e in n.elts):
            return True   # a vector written by hand (a list of counts such as [6, 7, 8] is not one)
    return False


def classify(root: pathlib.Path, collected: pathlib.Path) -> None:
    counts = {}
    for line in collected.read_text().splitlines():
        if "::" in line:
            f, fn = line.split("::")[0].split("/")[-1], line.split("::")[-1].split("[")[0]
            counts[(f, fn)] = counts.get((f, fn), 0) + 1
    flagged = {(f, name) for f, name, _, _ in res}
    table = {"outside": 0, "behaviour": 0, "self-referential (guard)": 0, "empty or cannot fail": 0}
    funcs = {k: 0 for k in table}
    for f in sorted(root.glob("test_*.py")):
        tree = ast.parse(f.read_text())
        helpers = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and not n.name.startswith("test_")}
        for fn in ast.walk(tree):
            if not (isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_")):
                continue
            seen, todo, nodes = set(), [fn], []
            while todo:   # the test and the same-file helpers and fixtures it reaches
                n = todo.pop()
                nodes.append(n)
                names = {x.id for x in ast.walk(n) if isinstance(x, ast.Name)} | {a.arg for a in getattr(n, "args", ast.arguments()).args}
                for h in names & helpers.keys() - seen:
                    seen.add(h)
                    todo.append(helpers[h])
            asserts = [x for n in nodes for x in ast.walk(n) if isinstance(x, ast.Assert)]
            calls = [ast.unparse(x.func).split(".")[-1] for n in nodes for x in ast.walk(n) if isinstance(x, ast.Call)]
            trivial = [a for a in asserts if isinstance(a.test, ast.Constant) or (
                isinstance(a.test, ast.Compare) and isinstance(a.test.ops[0], ast.In)
                and isinstance(a.test.comparators[0], ast.Tuple) and isinstance(a.test.left, ast.Tuple))]
            checked = any(k.arg == "check" and isinstance(k.value, ast.Constant) and k.value.value is True
                          for n in nodes for x in ast.walk(n) if isinstance(x, ast.Call) for k in x.keywords)
            if not [a for a in asserts if a not in trivial] and not checked and not any(ASSERTING.search(c) for c in calls):
                cls = "empty or cannot fail"
            elif fn.name in GUARDS:
                cls = "self-referential (guard)"
            else:
                names = {x.id for n in nodes for x in ast.walk(n) if isinstance(x, ast.Name)} | set(calls)
                sides = [s for n in nodes for x in ast.walk(n) if isinstance(x, ast.Assert) for s in ast.walk(x.test)]
                sides += [a for n in nodes for x in ast.walk(n) if isinstance(x, ast.Call)
                          and re.search(r"(allclose|approx|isclose|array_equal|almost_equal)$", ast.unparse(x.func)) for a in x.args]
                cls = "outside" if names & OUTSIDE_NAMES or any(_literal_number(s) for s in sides) else "behaviour"
            n = counts.get((f.name, fn.name), 0)
            table[cls] += n
            funcs[cls] += 1
    print(f"{'class':<28} {'collected tests':>15} {'functions':>10}")
    for k in table:
        print(f"{k:<28} {table[k]:>15} {funcs[k]:>10}")
    print(f"{'total':<28} {sum(table.values()):>15} {sum(funcs.values()):>10}")
    print("scan-flagged functions that are guards:", len({n for _, n in flagged} & GUARDS), "of", len(GUARDS))


if sys.argv[2:3] == ["--classify"]:
    classify(ROOT, pathlib.Path(sys.argv[3]))
