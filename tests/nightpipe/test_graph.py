"""Graph: schema validation with errors naming the node, JSON round trip, caching, identity."""

import json

import numpy as np
import pytest

from nightpipe.graph import (
    GraphError,
    Node,
    Graph,
    chain_graph,
    default_graph,
    load_graph,
    save_graph,
    validate_graph_dict,
)
from nightpipe.stages.blueshift import blueshift_Jensen2001
from nightpipe.stages.ward import tonemap_Ward1994


def img(seed=0, shape=(12, 16)):
    rng = np.random.default_rng(seed)
    return (10.0 ** rng.uniform(-4, 1, (*shape, 4))).astype(np.float32)


def test_default_graph_order_and_round_trip(tmp_path):
    g = default_graph()
    assert [n.op for n in g.topological_order()] == [
        "read", "blueshift", "detail", "glare", "ward", "display", "write"]
    p = tmp_path / "night.json"
    save_graph(g, p)
    g2 = load_graph(p)
    assert g2.to_dict() == g.to_dict()
    assert json.loads(p.read_text())["nightpipe_graph"] == 1


def test_chain_matches_direct_stage_calls():
    x = img()
    g = chain_graph(["blueshift", ("ward", {"ldmax": 80, "lwa": 0.05})])
    out = g.run(x, fov_deg=30).output
    ref = tonemap_Ward1994(blueshift_Jensen2001(x), L_dmax_cd_m2=80, L_wa_cd_m2=0.05)
    np.testing.assert_allclose(out, ref, rtol=1e-6)


def test_disabled_node_is_identity():
    x = img(1)
    g = chain_graph(["blueshift", "ward"])
    g.node("blueshift").enabled = False
    g.node("ward").enabled = False
    np.testing.assert_array_equal(g.run(x, fov_deg=30).output, x)


def test_context_lwa_is_from_the_input_and_overridable():
    x = img(2)
    g = chain_graph(["ward"])
    r = g.run(x, fov_deg=30, L_wa_cd_m2=0.3)
    np.testing.assert_allclose(r.output, tonemap_Ward1994(x, L_wa_cd_m2=0.3), rtol=1e-6)
    assert r.context.L_wa_cd_m2 == 0.3


def test_cache_reuses_identical_nodes():
    x = img(3)
    g = chain_graph(["blueshift", "ward"])
    cache = {}
    g.run(x, fov_deg=30, cache=cache)
    r2 = g.run(x, fov_deg=30, cache=cache)
    assert [s.cached for s in r2.stats if s.op in ("blueshift", "ward")] == [True, True]
    g.set_params("ward", ldmax=50)
    r3 = g.run(x, fov_deg=30, cache=cache)
    assert [s.cached for s in r3.stats if s.op in ("blueshift", "ward")] == [True, False]
    r4 = g.run(x * 2, fov_deg=30, cache=cache)
    assert not any(s.cached for s in r4.stats)


def test_branching_graph_two_outputs():
    d = {"nightpipe_graph": 1, "nodes": [
        {"id": "in", "op": "read"},
        {"id": "b", "op": "blueshift", "inputs": ["in"]},
        {"id": "w1", "op": "ward", "inputs": ["b"], "params": {"ldmax": 100}},
        {"id": "w2", "op": "ward", "inputs": ["b"], "params": {"ldmax": 200}},
        {"id": "o1", "op": "write", "inputs": ["w1"]},
        {"id": "o2", "op": "write", "inputs": ["w2"]}]}
    r = validate_graph_dict(d).run(img(4), fov_deg=30)
    assert set(r.outputs) == {"o1", "o2"}
    assert not np.allclose(r.outputs["o1"], r.outputs["o2"])


def base(nodes):
    return {"nightpipe_graph": 1, "nodes": nodes}


@pytest.mark.parametrize(
    "nodes,match",
    [
        ([{"id": "r", "op": "read"}, {"id": "x", "op": "sharpen", "inputs": ["r"]}],
         r"node 'x': unknown op 'sharpen'"),
        ([{"id": "r", "op": "read"}, {"id": "w", "op": "ward", "inputs": ["r"], "params": {"ldmx": 1}}],
         r"node 'w': unknown parameter 'ldmx'"),
        ([{"id": "r", "op": "read"}, {"id": "w", "op": "ward", "inputs": ["r"], "params": {"ldmax": "bright"}}],
         r"node 'w': parameter 'ldmax' expects float"),
        ([{"id": "r", "op": "read"}, {"id": "b", "op": "blueshift", "inputs": ["r"], "params": {"strength": 3}}],
         r"node 'b': parameter 'strength' must be ≤ 1"),
        ([{"id": "r", "op": "read"}, {"id": "w", "op": "ward"}], r"node 'w': missing input"),
        ([{"id": "r", "op": "read"}, {"id": "w", "op": "ward", "inputs": ["nope"]}],
         r"node 'w': input 'nope' is not a node"),
        ([{"id": "r", "op": "read"}, {"id": "a", "op": "ward", "inputs": ["b"]},
          {"id": "b", "op": "ward", "inputs": ["a"]}], r"cycle"),
        ([{"id": "r", "op": "read"}, {"id": "r", "op": "ward", "inputs": ["r"]}], r"duplicate node id"),
        ([{"id": "r", "op": "read"}, {"id": "d", "op": "display", "inputs": ["r"]},
          {"id": "w", "op": "ward", "inputs": ["d"]}], r"display-encoded"),
        ([{"id": "w", "op": "ward", "inputs": []}], r"no read node"),
    ],
)
def test_invalid_graphs_name_the_node(nodes, match):
    with pytest.raises(GraphError, match=match):
        validate_graph_dict(base(nodes))


def test_version_and_json_errors(tmp_path):
    with pytest.raises(GraphError, match="version 7"):
        validate_graph_dict({"nightpipe_graph": 7, "nodes": []})
    p = tmp_path / "bad.json"
    p.write_text('{"nightpipe_graph": 1,\n "nodes": [}')
    with pytest.raises(GraphError, match=r"bad.json:2:\d+: invalid JSON"):
        load_graph(p)
    with pytest.raises(GraphError, match="cannot read graph file"):
        load_graph(tmp_path / "missing.json")


def test_no_read_node():
    with pytest.raises(GraphError, match="no read node"):
        Graph([Node("w", "write", inputs=[])]).validate()


def test_input_array_not_modified():
    x = img(5)
    before = x.copy()
    chain_graph(["blueshift", "ward"]).run(x, fov_deg=30)
    np.testing.assert_array_equal(x, before)


def test_schema_file_lists_the_registry_ops_and_examples_load():
    from pathlib import Path

    from nightpipe.graph import OPS

    root = Path(__file__).resolve().parents[2]
    schema = json.loads((root / "nightpipe" / "schema" / "graph.schema.json").read_text())
    assert set(schema["properties"]["nodes"]["items"]["properties"]["op"]["enum"]) == set(OPS)
    for p in sorted((root / "examples" / "graphs").glob("*.json")):
        g = load_graph(p)
        assert g.name == p.stem


def _branches():
    return validate_graph_dict({"nightpipe_graph": 1, "nodes": [
        {"id": "in", "op": "read"},
        {"id": "b1", "op": "blueshift", "inputs": ["in"]},
        {"id": "b2", "op": "blueshift", "inputs": ["in"]},  # same content hash as b1
        {"id": "w1", "op": "ward", "inputs": ["b1"], "params": {"ldmax": 100}},
        {"id": "w2", "op": "ward", "inputs": ["b2"], "params": {"ldmax": 200}},
        {"id": "o1", "op": "write", "inputs": ["w1"]},
        {"id": "o2", "op": "write", "inputs": ["w2"]}]})


def test_keep_results_false_gives_the_same_outputs_and_drops_intermediates():
    x = img(5)
    full = _branches().run(x, fov_deg=30)
    lean = _branches().run(x, fov_deg=30, keep_results=False)
    assert set(lean.outputs) == {"o1", "o2"}
    for k in full.outputs:
        np.testing.assert_array_equal(lean.outputs[k], full.outputs[k])
    # only what the write nodes hand out is left
    assert set(full.results) == {"in", "b1", "b2", "w1", "w2", "o1", "o2"}
    assert set(lean.results) <= {"w1", "w2", "o1", "o2"}
    assert all(any(r is o for o in lean.outputs.values()) for r in lean.results.values())
    # the within-run content-hash cache still serves b2 from b1 when intermediates are released
    assert [s.cached for s in lean.stats if s.node in ("b1", "b2")] == [False, True]


def test_keep_results_false_releases_the_input_when_the_caller_hands_it_over():
    import weakref

    class Frame(np.ndarray):  # ndarray subclasses can be weakly referenced
        pass

    x = img(6).view(Frame)
    ref = weakref.ref(x)
    seen = []

    def progress(node_id):  # called before each stage runs
        seen.append((node_id, ref() is not None))

    r = chain_graph(["blueshift", "ward"]).run(x, fov_deg=30, keep_results=False, progress=progress)
    del x
    assert ref() is None  # nothing in the run or its result holds the input
    assert r.output.shape == (12, 16, 4)
    assert seen[0] == ("blueshift", True)


def test_per_pixel_stages_write_over_intermediates_only_when_nothing_else_reads_them():
    x = img(7)
    before = x.copy()
    full = _branches().run(x, fov_deg=30)
    # keep_results=False, input not handed over: the caller's array is left alone
    lean = _branches().run(x, fov_deg=30, keep_results=False)
    np.testing.assert_array_equal(x, before)
    for k in full.outputs:
        np.testing.assert_array_equal(lean.outputs[k], full.outputs[k])
    # a chain with the input handed over: blueshift writes over the input, ward over blueshift's
    # result (one array all the way), and the output is the one of an ordinary run
    ref = chain_graph(["blueshift", "ward"]).run(before.copy(), fov_deg=30).output
    y = before.copy()
    r = chain_graph(["blueshift", "ward"]).run(y, fov_deg=30, keep_results=False,
                                               consume_input=True)
    assert r.output is y
    np.testing.assert_array_equal(r.output, ref)
    # a branch that still reads the input keeps the per-pixel stage off it
    g = validate_graph_dict({"nightpipe_graph": 1, "nodes": [
        {"id": "in", "op": "read"},
        {"id": "b", "op": "blueshift", "inputs": ["in"]},
        {"id": "w", "op": "ward", "inputs": ["in"], "params": {"ldmax": 50}},
        {"id": "o1", "op": "write", "inputs": ["b"]},
        {"id": "o2", "op": "write", "inputs": ["w"]}]})
    want = g.run(before.copy(), fov_deg=30)
    z = before.copy()
    got = g.run(z, fov_deg=30, keep_results=False, consume_input=True)
    for k in want.outputs:
        np.testing.assert_array_equal(got.outputs[k], want.outputs[k])
    assert sum(o is z for o in got.outputs.values()) <= 1
