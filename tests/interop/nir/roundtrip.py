#!/usr/bin/env python3
"""NIR 1.0.8 as the oracle of s2act's NIR files (tests/tests/nir.rs).

  roundtrip.py check FILE.nir < EXPECTED.json   reads FILE.nir with nir.read (type_check=True)
                                                and prints `equal`, or every difference, against
                                                the graph s2act says it wrote
  roundtrip.py write FILE.nir                   writes a small spiking chain with nir.write
                                                (gzip, as users' files are) and prints it as JSON

The JSON form: {"nodes": {name: {"type": T, "params": {p: {"shape", "dtype", "values"}}}},
"edges": [[src, dst], ...] sorted}. Parameters are the ones nir.write stores (Input and Output
store `shape`). Never used by s2act itself.
"""
import json
import sys

import nir
import numpy as np

# The datasets nir.write stores per node type (to_dict minus `type`, metadata and graph parts).
def params_of(node):
    d = node.to_dict()
    out = {}
    for k, v in d.items():
        if k in ("type", "metadata", "nodes", "edges", "input_type", "output_type"):
            continue
        a = np.asarray(v)
        out[k] = {
            "shape": list(a.shape),
            "dtype": {"float32": "float32", "float64": "float64", "int64": "int64"}.get(str(a.dtype), str(a.dtype)),
            "values": [float(x) for x in a.reshape(-1)],
        }
    return out


def describe(g):
    nodes = {}
    for name, n in g.nodes.items():
        params = params_of(n)
        if isinstance(n, nir.NIRGraph):
            params["graph"] = describe(n)
        nodes[name] = {"type": type(n).__name__, "params": params}
    return {"nodes": nodes, "edges": sorted([list(e) for e in g.edges])}


def diff(a, b, path=""):
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'ours' if k in a else 'nir.read'}")
            else:
                out += diff(a[k], b[k], f"{path}/{k}")
    elif a != b:
        out.append(f"{path}: ours {str(a)[:200]} != nir.read {str(b)[:200]}")
    return out


def main():
    mode, path = sys.argv[1], sys.argv[2]
    if mode == "check":
        expected = json.load(sys.stdin)
        g = nir.read(path, type_check=True)
        problems = diff(expected, describe(g))
        print("equal" if not problems else "\n".join(problems))
    elif mode == "write":
        rng = np.random.default_rng(3)
        g = nir.NIRGraph(
            nodes={
                "input": nir.Input(input_type={"input": np.array([3])}),
                "fc": nir.Affine(
                    weight=rng.uniform(0, 1, (4, 3)).astype(np.float32),
                    bias=np.zeros(4, dtype=np.float32),
                ),
                "lif": nir.CubaLIF(
                    tau_syn=np.full(4, 1e-3),
                    tau_mem=np.full(4, 2e-3),
                    r=np.full(4, 10.0),
                    v_leak=np.zeros(4),
                    v_threshold=np.ones(4),
                    w_in=np.ones(4),
                ),
                "output": nir.Output(output_type={"output": np.array([4])}),
            },
            edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")],
        )
        nir.write(path, g)
        print(json.dumps(describe(g)))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
