"""Export small torch actors whose activation is spelled the ways users and libraries write it.

Usage: python export_torch_forms.py OUT_DIR   (in the venv of tests/interop/requirements-torch.txt)

Writes OUT_DIR/torch-<form>.onnx, one per form, and prints each name. The committed copies in
tests/cases/onnx/ were written by torch 2.16.0+cu132 (onnx 1.24.0, onnxscript 0.7.2) with the
dynamo exporter (torch.onnx.export(..., dynamo=True), the default) at opset 18, and one (torch-legacy-*)
with the TorchScript exporter (dynamo=False) at opset 17. torch's exporter output is not
byte-stable across versions, so these files are fixtures, regenerated only on purpose, and no
test compares them with a fresh export; per-node stack traces and value_info are stripped. Each actor is 6-16-16-3 with seeded weights; the
hidden biases put the pre-activations where the form is accurate in float32 (the plain
formula underflows below y = -0.3 at gamma = 0.003, METHOD.md section 2.5).

The activations are our own torch code written from the formulas (METHOD.md section 2):
r(J) = amplitude / (tau_ref + tau_rc * ln(1 + v_th / (sigma * softplus((J - v_th) / sigma)))).
The nengo-dl form follows the structure of nengo-dl's SoftLIFRate builder: the scaled input is
replaced by 0 where it is below -20 before the softplus, and there the log term is replaced by
its asymptote -js - ln(sigma) (v_th = 1).
"""
import math
import os
import sys

import onnx
import torch
from torch import nn

SWITCH = -20.0


class SoftLifRateNengoDl(nn.Module):
    """nengo-dl's guarded SoftLIFRate (v_th = 1): a where on the scaled input, softplus times
    sigma, log1p of the reciprocal, and the asymptote -js - log(sigma) below the switch."""

    def __init__(self, sigma=0.02, tau_rc=0.02, tau_ref=0.002, amplitude=0.02):
        super().__init__()
        self.sigma, self.tau_rc, self.tau_ref, self.amplitude = sigma, tau_rc, tau_ref, amplitude

    def forward(self, j):
        j = j - 1.0
        js = j / self.sigma
        valid = js > SWITCH
        js_safe = torch.where(valid, js, torch.zeros_like(js))
        z = nn.functional.softplus(js_safe) * self.sigma
        q = torch.where(valid, torch.log1p(torch.reciprocal(z)), -js - math.log(self.sigma))
        return self.amplitude / (self.tau_ref + self.tau_rc * q)


class SoftplusBeta(nn.Module):
    """Theta(y) = gamma * softplus(y / gamma) written as torch.nn.Softplus(beta=1/gamma,
    threshold=20), the plain formula with log1p."""

    def __init__(self, gamma=0.003, v_th=1.0, tau_m=1.0):
        super().__init__()
        self.theta = nn.Softplus(beta=1.0 / gamma, threshold=20.0)
        self.v_th, self.tau_m = v_th, tau_m

    def forward(self, i):
        return 1.0 / (self.tau_m * torch.log1p(self.v_th / self.theta(i - self.v_th)))


class PlainLog1p(nn.Module):
    """The plain formula with torch.log1p and F.softplus (beta 1, threshold 20)."""

    def __init__(self, gamma=0.003, v_th=1.0, tau_m=0.5, tau_ref=0.01):
        super().__init__()
        self.gamma, self.v_th, self.tau_m, self.tau_ref = gamma, v_th, tau_m, tau_ref

    def forward(self, i):
        z = self.gamma * nn.functional.softplus((i - self.v_th) / self.gamma)
        return 1.0 / (self.tau_ref + self.tau_m * torch.log1p(self.v_th / z))


class PlainLogOnePlus(PlainLog1p):
    """The plain formula with torch.log(1 + u) instead of log1p."""

    def forward(self, i):
        z = self.gamma * nn.functional.softplus((i - self.v_th) / self.gamma)
        return 1.0 / (self.tau_ref + self.tau_m * torch.log(1.0 + self.v_th / z))


class ReciprocalProducts(nn.Module):
    """Every division written as a product with a reciprocal: x * (1/gamma) with the
    reciprocal precomputed in Python, torch.reciprocal for the variable ones."""

    def __init__(self, gamma=0.004, v_th=1.5, tau_m=1.0, amplitude=2.0):
        super().__init__()
        self.inv_gamma, self.gamma, self.v_th, self.tau_m, self.amplitude = 1.0 / gamma, gamma, v_th, tau_m, amplitude

    def forward(self, i):
        z = nn.functional.softplus((i - self.v_th) * self.inv_gamma) * self.gamma
        q = torch.log1p(self.v_th * torch.reciprocal(z))
        return self.amplitude * torch.reciprocal(self.tau_m * q)


class WhereOnRates(nn.Module):
    """The safe two-branch form with the torch.where on the rates: the plain branch above the
    switch, the asymptote ln(v_th) - ln(gamma) - s below, the rate computed in each."""

    def __init__(self, gamma=0.003, v_th=1.0, tau_m=1.0, tau_ref=0.0):
        super().__init__()
        self.gamma, self.v_th, self.tau_m, self.tau_ref = gamma, v_th, tau_m, tau_ref

    def forward(self, i):
        s = (i - self.v_th) / self.gamma
        plain = 1.0 / (self.tau_ref + self.tau_m * torch.log1p(self.v_th / (self.gamma * nn.functional.softplus(s))))
        tail = 1.0 / (self.tau_ref + self.tau_m * (math.log(self.v_th) - math.log(self.gamma) - s))
        return torch.where(s > SWITCH, plain, tail)


class FoldedConstants(nn.Module):
    """Constants folded by hand: 1/gamma and v_th/gamma precomputed, tau_m times the log's
    argument scale merged, the same parameters (and so the same initializers) in both
    layers: r = a / (tau_m * log1p(k / softplus(y * ig))) with k = v_th/gamma, ig = 1/gamma."""

    def __init__(self, gamma=0.02, v_th=1.0, tau_m=0.02, amplitude=0.02):
        super().__init__()
        self.ig, self.k, self.tau_m, self.amplitude = 1.0 / gamma, v_th / gamma, tau_m, amplitude
        self.v_th = v_th

    def forward(self, i):
        return self.amplitude / (self.tau_m * torch.log1p(self.k / nn.functional.softplus((i - self.v_th) * self.ig)))


class LogOnePlusExp(nn.Module):
    """Softplus written out as torch.log(1 + torch.exp(s)), with gamma = 0.1 so that exp stays
    finite in float32 over the layer's range."""

    def __init__(self, gamma=0.1, v_th=1.0):
        super().__init__()
        self.gamma, self.v_th = gamma, v_th

    def forward(self, i):
        s = (i - self.v_th) / self.gamma
        z = self.gamma * torch.log(1.0 + torch.exp(s))
        return 1.0 / torch.log1p(self.v_th / z)


class StableSoftplusByHand(nn.Module):
    """Softplus written as relu(s) + log1p(exp(-|s|)) with |s| as a where: no rule reads this
    softplus, so only the numeric fit recognizes the activation."""

    def __init__(self, gamma=0.003, v_th=1.0):
        super().__init__()
        self.gamma, self.v_th = gamma, v_th

    def forward(self, i):
        s = (i - self.v_th) / self.gamma
        sp = torch.relu(s) + torch.log1p(torch.exp(-torch.where(s > 0, s, -s)))
        return 1.0 / torch.log1p(self.v_th / (self.gamma * sp))


class ReluClamp(nn.Module):
    def forward(self, x):
        return torch.clamp(x, min=0.0)


class ReluWhere(nn.Module):
    def forward(self, x):
        return torch.where(x > 0, x, 0.0)


class ReluMask(nn.Module):
    def forward(self, x):
        return x * (x > 0)


class Actor(nn.Module):
    """6-16-16-3 with `act` after each hidden layer; hidden biases shifted by `bias_shift`."""

    def __init__(self, act, seed, bias_shift=0.0, weight_scale=1.0, sizes=(6, 16, 16, 3)):
        super().__init__()
        torch.manual_seed(seed)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes, sizes[1:]))
        with torch.no_grad():
            for layer in self.layers:
                layer.weight.mul_(weight_scale)
            for layer in self.layers[:-1]:
                layer.bias.add_(bias_shift)
        self.act = act

    def forward(self, obs):
        x = obs
        for layer in self.layers[:-1]:
            x = self.act(layer(x))
        return self.layers[-1](x)


# name -> (activation, seed, hidden bias shift, weight scale, exporter). Plain forms keep their
# pre-activations above y = -0.3 (bias above v_th, small weights: checked below) so that
# float32 onnxruntime agrees with the exact curve; the guarded forms are accurate everywhere.
DYNAMO, LEGACY = "dynamo", "legacy"
FORMS = {
    "torch-nengo-dl-soft-lif-rate": (SoftLifRateNengoDl(), 1, 0.5, 1.0, DYNAMO),
    "torch-legacy-nengo-dl-soft-lif-rate": (SoftLifRateNengoDl(), 1, 0.5, 1.0, LEGACY),
    "torch-softplus-beta-threshold": (SoftplusBeta(), 2, 1.5, 0.1, DYNAMO),
    "torch-plain-log1p": (PlainLog1p(), 3, 1.5, 0.1, DYNAMO),
    "torch-plain-log-one-plus": (PlainLogOnePlus(), 4, 1.5, 0.1, DYNAMO),
    "torch-log-one-plus-exp": (LogOnePlusExp(), 5, 1.5, 0.1, DYNAMO),
    "torch-reciprocal-products": (ReciprocalProducts(), 6, 2.0, 0.1, DYNAMO),
    "torch-where-on-rates": (WhereOnRates(), 7, 0.5, 1.0, DYNAMO),
    "torch-folded-constants": (FoldedConstants(), 8, 1.5, 0.1, DYNAMO),
    "torch-stable-softplus-by-hand": (StableSoftplusByHand(), 9, 1.5, 0.1, DYNAMO),
    "torch-relu-clamp": (ReluClamp(), 10, 0.0, 1.0, DYNAMO),
    "torch-relu-where": (ReluWhere(), 11, 0.0, 1.0, DYNAMO),
    "torch-relu-mask": (ReluMask(), 12, 0.0, 1.0, DYNAMO),
}
PLAIN = {"torch-softplus-beta-threshold", "torch-plain-log1p", "torch-plain-log-one-plus", "torch-log-one-plus-exp",
         "torch-reciprocal-products", "torch-folded-constants", "torch-stable-softplus-by-hand"}

# The dynamo exporter's default opset in torch 2.16; the legacy TorchScript exporter writes 17.
OPSET = {DYNAMO: 18, LEGACY: 17}


def export(name, actor, exporter, out):
    actor.eval()
    obs = torch.rand(4, 6) * 2 - 1
    path = os.path.join(out, f"{name}.onnx")
    common = dict(input_names=["obs"], output_names=["logits"], opset_version=OPSET[exporter])
    if exporter == DYNAMO:
        batch = torch.export.Dim("batch")
        torch.onnx.export(actor, (obs,), path, dynamo=True, dynamic_shapes={"obs": {0: batch}},
                          external_data=False, **common)
    else:
        torch.onnx.export(actor, (obs,), path, dynamo=False, dynamic_axes={"obs": {0: "batch"}}, **common)
    strip(path)
    return path


def strip(path):
    """Drops what only documents the export (per-node stack traces with this machine's paths,
    value_info, doc strings), so the fixture is small and holds only the computation."""
    m = onnx.load(path)
    for n in m.graph.node:
        del n.metadata_props[:]
        n.doc_string = ""
    del m.graph.value_info[:]
    m.doc_string = ""
    onnx.checker.check_model(m, full_check=True)
    onnx.save(m, path)


def lowest_pre_activation(actor, v_th):
    """The smallest y = I - v_th any hidden layer sees over random observations in [-1, 1]."""
    x, lowest = torch.rand(4096, 6) * 2 - 1, float("inf")
    with torch.no_grad():
        for layer in actor.layers[:-1]:
            i = layer(x)
            lowest = min(lowest, float((i - v_th).min()))
            x = actor.act(i)
    return lowest


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    for name, (act, seed, shift, scale, exporter) in FORMS.items():
        actor = Actor(act, seed, shift, scale)
        if name in PLAIN:
            low = lowest_pre_activation(actor, act.v_th)
            assert low > -0.25, f"{name}: pre-activations reach {low}, where the float32 plain formula underflows"
        export(name, actor, exporter, out)
        print(name)


if __name__ == "__main__":
    main()
