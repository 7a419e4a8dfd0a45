"""Build ONNX test models with the `onnx` package, in the shapes torch.onnx.export writes.

Usage: python make_cases.py OUT_DIR

Each model is checked with onnx.checker (full_check, which runs shape inference). The
soft-ReLLIF subgraphs follow METHOD.md section 2.7: Gemm with transB=1; F.softplus as
Where(x > 20, x, Softplus(x)); log1p as Log(Add(., 1)); scalar a / b as Mul(Reciprocal(b), a);
one scalar initializer shared by several uses; the numerically safe two-branch form with a
Where on x/gamma > -20 and its constant branch broadcast through Shape + Expand.
"""
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

RNG = np.random.default_rng(20261213)


def linear(nodes, inits, name, x, n_out, n_in, bias_lo, bias_hi, scale=1.0):
    w = (RNG.uniform(-1, 1, size=(n_out, n_in)) * scale / np.sqrt(n_in)).astype(np.float32)
    b = RNG.uniform(bias_lo, bias_hi, size=(n_out,)).astype(np.float32)
    inits += [numpy_helper.from_array(w, f"{name}.weight"), numpy_helper.from_array(b, f"{name}.bias")]
    y = f"/{name}/Gemm_output_0"
    nodes.append(helper.make_node("Gemm", [x, f"{name}.weight", f"{name}.bias"], [y], name=f"/{name}/Gemm",
                                  alpha=1.0, beta=1.0, transB=1))
    return y


class Scalars:
    """Scalar initializers shared by value, as torch's exporter merges equal constants."""

    def __init__(self, inits):
        self.inits = inits
        self.names = {}

    def __call__(self, v):
        v = np.float32(v)
        key = v.tobytes()
        if key not in self.names:
            name = f"_val_{len(self.names)}"
            self.inits.append(numpy_helper.from_array(np.array(v, dtype=np.float32), name))
            self.names[key] = name
        return self.names[key]


def plain(nodes, c, p, x, v_th=1.0, gamma=0.003, tau_m=1.0, tau_ref=0.0, amp=1.0, sub=False):
    """amp / (tau_ref + tau_m * log1p(v_th / (gamma * softplus((x - v_th) / gamma))))"""
    o = lambda s: f"/{p}/{s}_output_0"
    n = lambda op, ins, out, **kw: nodes.append(helper.make_node(op, ins, [o(out)], name=f"/{p}/{out}", **kw))
    y = x
    if sub:
        n("Sub", [x, c(v_th)], "Sub")
        y = o("Sub")
    n("Div", [y, c(gamma)], "Div")
    n("Greater", [o("Div"), c(20.0)], "Greater")
    n("Softplus", [o("Div")], "Softplus")
    n("Where", [o("Greater"), o("Div"), o("Softplus")], "Where")
    n("Mul", [o("Where"), c(gamma)], "Mul")
    n("Reciprocal", [o("Mul")], "Reciprocal")
    frac = o("Reciprocal")
    if v_th != 1.0:
        n("Mul", [o("Reciprocal"), c(v_th)], "Mul_v")
        frac = o("Mul_v")
    n("Add", [frac, c(1.0)], "Add")
    n("Log", [o("Add")], "Log")
    n("Mul", [o("Log"), c(tau_m)], "Mul_1")
    den = o("Mul_1")
    if tau_ref != 0.0:
        n("Add", [c(tau_ref), o("Mul_1")], "Add_1")
        den = o("Add_1")
    n("Reciprocal", [den], "Reciprocal_1")
    if amp == 1.0:
        return o("Reciprocal_1")
    n("Mul", [o("Reciprocal_1"), c(amp)], "Mul_2")
    return o("Mul_2")


def two_branch(nodes, c, p, x, v_th=1.0, gamma=0.003, tau_m=1.0):
    """nengo-dl's SoftLIFRate: where(s > -20, 1/(tau_m log1p(v_th/(gamma sp(s)))), 1/(tau_m (ln v_th - ln gamma - s)))"""
    o = lambda s: f"/{p}/{s}_output_0"
    n = lambda op, ins, out, **kw: nodes.append(helper.make_node(op, ins, [o(out)], name=f"/{p}/{out}", **kw))
    a = plain(nodes, c, f"{p}/a", x, v_th=v_th, gamma=gamma, tau_m=tau_m)
    s = f"/{p}/a/Div_output_0"
    n("Greater", [s, c(-20.0)], "Greater")
    n("Shape", [s], "Shape")
    n("Expand", [c(np.log(v_th) - np.log(gamma)), o("Shape")], "Expand")
    n("Sub", [o("Expand"), s], "Sub")
    n("Mul", [o("Sub"), c(tau_m)], "Mul")
    n("Reciprocal", [o("Mul")], "Reciprocal")
    n("Where", [o("Greater"), a, o("Reciprocal")], "Where")
    return o("Where")


def model(name, sizes, act, opset=18, scale=1.0, hidden_bias=(0.9, 1.3)):
    nodes, inits = [], []
    c = Scalars(inits)
    x = "obs"
    for l in range(len(sizes) - 1):
        last = l == len(sizes) - 2
        lo, hi = (-0.1, 0.1) if last else hidden_bias
        x = linear(nodes, inits, f"fc{l + 1}", x, sizes[l + 1], sizes[l], lo, hi, scale)
        if not last:
            x = act(nodes, c, f"act{l + 1}", x)
    nodes.append(helper.make_node("Identity", [x], ["logits"], name="/Identity"))
    graph = helper.make_graph(
        nodes, "main_graph",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", sizes[0]])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", sizes[-1]])],
        inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="pytorch",
                          producer_version="2.5.0", ir_version=8)
    return name, m


def relu(nodes, c, p, x):
    y = f"/{p}/Relu_output_0"
    nodes.append(helper.make_node("Relu", [x], [y], name=f"/{p}/Relu"))
    return y


def flatten_reshape():
    """TorchScript's x.view(x.size(0), -1): Shape, Gather, Unsqueeze, Concat, Reshape (opset 13)."""
    nodes, inits = [], []
    inits += [numpy_helper.from_array(np.array(0, dtype=np.int64), "zero"),
              numpy_helper.from_array(np.array([0], dtype=np.int64), "axes"),
              numpy_helper.from_array(np.array([-1], dtype=np.int64), "minus1")]
    nodes += [helper.make_node("Shape", ["obs"], ["shape"], name="/Shape"),
              helper.make_node("Gather", ["shape", "zero"], ["n"], name="/Gather", axis=0),
              helper.make_node("Unsqueeze", ["n", "axes"], ["n1"], name="/Unsqueeze"),
              helper.make_node("Concat", ["n1", "minus1"], ["target"], name="/Concat", axis=0),
              helper.make_node("Reshape", ["obs", "target"], ["flat"], name="/Reshape")]
    h = linear(nodes, inits, "fc1", "flat", 8, 6, -0.2, 0.2)
    nodes.append(helper.make_node("Relu", [h], ["h1"], name="/Relu"))
    out = linear(nodes, inits, "fc2", "h1", 3, 8, -0.2, 0.2)
    nodes.append(helper.make_node("Identity", [out], ["logits"], name="/Identity"))
    graph = helper.make_graph(nodes, "main_graph",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", 2, 3])],
                              [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", 3])], inits)
    return "py-flatten-reshape-opset13", helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], ir_version=7)


def function_model():
    """The activation as a model-local function in domain ai.s2act (inlined by s2act)."""
    body = [helper.make_node("Constant", [], ["g"], value_float=0.003),
            helper.make_node("Div", ["x", "g"], ["s"]),
            helper.make_node("Softplus", ["s"], ["sp"]),
            helper.make_node("Mul", ["sp", "g"], ["z"]),
            helper.make_node("Reciprocal", ["z"], ["q"]),
            helper.make_node("Constant", [], ["one"], value_float=1.0),
            helper.make_node("Add", ["q", "one"], ["q1"]),
            helper.make_node("Log", ["q1"], ["l"]),
            helper.make_node("Reciprocal", ["l"], ["r"])]
    fn = helper.make_function("ai.s2act", "SoftReLLIF", ["x"], ["r"], body,
                              opset_imports=[helper.make_opsetid("", 18)])
    nodes, inits = [], []
    h = linear(nodes, inits, "fc1", "obs", 8, 4, 0.9, 1.3, 0.5)
    nodes.append(helper.make_node("SoftReLLIF", [h], ["h1"], name="/act1", domain="ai.s2act"))
    out = linear(nodes, inits, "fc2", "h1", 2, 8, -0.1, 0.1)
    nodes.append(helper.make_node("Identity", [out], ["logits"], name="/Identity"))
    graph = helper.make_graph(nodes, "main_graph",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", 4])],
                              [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", 2])], inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18), helper.make_opsetid("ai.s2act", 1)],
                          functions=[fn], ir_version=8)
    return "py-model-local-function", m


def cases():
    yield model("py-actor-plain-30-64-64-5", [30, 64, 64, 5], plain, opset=18, scale=0.25)
    yield model("py-actor-two-branch-12-64-64-10", [12, 64, 64, 10], two_branch, opset=17)
    # nengo-style constants: tau_rc = amplitude = 0.02 share one initializer; v_th via Sub.
    yield model("py-shared-constants-sub-tauref", [6, 16, 4],
                lambda nodes, c, p, x: plain(nodes, c, p, x, v_th=1.0, gamma=0.02, tau_m=0.02, tau_ref=0.002,
                                             amp=0.02, sub=True), opset=17, scale=0.25, hidden_bias=(1.5, 2.0))
    yield model("py-relu-6-64-64-5", [6, 64, 64, 5], relu, opset=17)
    yield flatten_reshape()
    yield function_model()


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    for name, m in cases():
        onnx.checker.check_model(m, full_check=True)
        onnx.save(m, os.path.join(out, f"{name}.onnx"))
        print(name)


if __name__ == "__main__":
    main()
