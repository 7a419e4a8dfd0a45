#!/usr/bin/env python3
"""Self-check of the Lava netx oracle: hand-written netx files vs. s2act's Loihi-1 equations.

Usage: python selfcheck.py [-k NAME] [--keep DIR]     (in the venv of `setup.py lava`)

Each case describes a small feed-forward network in Loihi-1 integers (decay_u, decay_v,
vth_mant, bias_mant/bias_exp, weight mantissa + wgt_exp, refract_delay, vmin/vmax), writes it
as a netx HDF5 file with the mapping an exporter should use (`to_netx`), runs it through
run_netx.py's `run` (Lava 0.10.0 fixed_pt models) and compares u, v and spikes of every layer
at every step with a numpy restatement of LOIHI.md §4.2 (`simulate`, variant "loihi1").

"match" cases must agree exactly, step for step and with no offset. "differs" cases are the
features netx cannot carry: they must disagree with Loihi 1 AND agree exactly with the same
equations under Lava's rules (variant "lava", or the documented per-case substitution), which
pins down what the difference is. Two more checks: weight-path-fuzz (netx's weight
rescaling on 20,000 random matrices, no simulation) and cli-json (run_netx.py as a command).
Prints one line per check and a closing "N passed, M failed" line; exits non-zero on any
failure. About 10 s.
"""
import argparse
import copy
import os
import sys
import tempfile

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.dont_write_bytecode = True  # no __pycache__ beside the sources
import run_netx  # noqa: E402

V_LIMIT = (1 << 23) - 1


# --------------------------------------------------------------------------------------------
# s2act's Loihi-1 equations (LOIHI.md §4.2), and Lava's variant of them
# --------------------------------------------------------------------------------------------


def wrap(x, bits):
    """Two's-complement wrap into [-2^bits, 2^bits - 1]."""
    m = 1 << (bits + 1)
    return ((x + (1 << bits)) % m) - (1 << bits)


def sdiv12(x, r):
    """sign(x) * ((|x| * r) >> 12): multiply by r/4096 rounding toward zero."""
    return np.sign(x) * ((np.abs(x) * r) >> 12)


def per_neuron(value, n):
    return np.broadcast_to(np.asarray(value, dtype=np.int64), (n,)).copy()


class Layer:
    """One Loihi-1 layer: its compartments and the synapses into it (from the previous layer,
    or from the host's input channels for the first layer)."""

    def __init__(self, mant, wgt_exp=0, decay_u=4095, decay_v=0, vth_mant=100, bias_mant=0,
                 bias_exp=0, refract_delay=1, vmin=-V_LIMIT, vmax=V_LIMIT, host_bias=False):
        self.mant = np.asarray(mant, dtype=np.int64)  # [out, in]
        self.n = self.mant.shape[0]
        self.wgt_exp = np.broadcast_to(np.asarray(wgt_exp, dtype=np.int64), self.mant.shape)
        self.decay_u = per_neuron(decay_u, self.n)
        self.decay_v = per_neuron(decay_v, self.n)
        self.vth_mant = per_neuron(vth_mant, self.n)
        self.bias_mant = per_neuron(bias_mant, self.n)
        self.bias_exp = per_neuron(bias_exp, self.n)
        self.refract_delay = per_neuron(refract_delay, self.n)
        self.vmin, self.vmax = vmin, vmax
        # host_bias: the layer is bias-driven input compartments (s2act's rate/host-affine
        # encodings): no synapses; exported as a netx `input` layer with a neuron group.
        self.host_bias = host_bias

    def w_eff(self):
        """mant * 2^(6 + wgt_exp), rounding toward zero like the chip (LOIHI.md §5)."""
        shift = 6 + self.wgt_exp
        up = self.mant * (1 << np.maximum(shift, 0))
        down = np.sign(self.mant) * (np.abs(self.mant) >> np.maximum(-shift, 0))
        return np.where(shift >= 0, up, down)

    def bias(self):
        return self.bias_mant << self.bias_exp


def simulate(layers, steps, in_spikes, variant="loihi1"):
    """Per-layer u, v (after reset) and spikes for steps 0..steps-1.

    variant "loihi1": LOIHI.md §4.2 (q wraps at 21 bits, u and u + bias wrap at 24 bits, v is
    clamped to [vmin, vmax], refractory counter), spikes arrive one step later at every hop,
    host input spikes too.
    variant "lava": PyLifModelBitAcc's rules (lava/proc/lif/models.py:138-186): no q wrap, u wraps
    once when > 2^23 or <= -2^23, bias added to v unwrapped, v clipped to +-(2^23 - 1), no
    refractory period (vmin, vmax and refract_delay are ignored).
    """
    n_in = layers[0].mant.shape[1]
    prev = [np.zeros(n_in, dtype=bool)]  # spikes of the previous layer at the previous step
    state = [dict(u=np.zeros(L.n, np.int64), v=np.zeros(L.n, np.int64),
                  ref=np.zeros(L.n, np.int64)) for L in layers]
    rec = [dict(u=[], v=[], spikes=[]) for _ in layers]
    last = [np.zeros(L.n, dtype=bool) for L in layers]
    for t in range(steps):
        inp = np.zeros(n_in, dtype=bool)
        if t - 1 >= 0 and t - 1 < len(in_spikes):
            inp[list(in_spikes[t - 1])] = True  # host spikes of step t-1 arrive at step t
        sources = [inp] + last[:-1]
        now = []
        for L, st, src, r in zip(layers, state, sources, rec):
            q = np.zeros(L.n, np.int64) if L.host_bias else L.w_eff()[:, src].sum(axis=1)
            u0, v0 = st["u"], st["v"]
            if variant == "loihi1":
                q = wrap(q, 21)
                u = wrap(sdiv12(u0, 4096 - L.decay_u - 1) + q, 23)
                u2 = wrap(u + L.bias(), 23)
                v = np.clip(sdiv12(v0, 4096 - L.decay_v) + u2, L.vmin, L.vmax)
                v = np.where(st["ref"] > 0, 0, v)
                spk = v > (L.vth_mant << 6)
                v = np.where(spk, 0, v)
                ref = np.where(spk, L.refract_delay, st["ref"])
                st["ref"] = np.maximum(ref - 1, 0)
            else:
                u = sdiv12(u0, 4096 - L.decay_u - 1) + q
                u = np.where(u > (1 << 23), u - (1 << 24), u)
                u = np.where(u <= -(1 << 23), u + (1 << 24), u)
                v = np.clip(sdiv12(v0, 4096 - L.decay_v) + u + L.bias(), -V_LIMIT, V_LIMIT)
                spk = v > (L.vth_mant << 6)
                v = np.where(spk, 0, v)
            st["u"], st["v"] = u, v
            r["u"].append(u.tolist())
            r["v"].append(v.tolist())
            r["spikes"].append(np.flatnonzero(spk).tolist())
            now.append(spk)
        last = now
    return rec


# --------------------------------------------------------------------------------------------
# The exporter mapping (what the Rust netx writer should do) and its carry checks
# --------------------------------------------------------------------------------------------


def carry_problems(layers):
    """Why netx/Lava cannot reproduce these layers exactly (empty: it can)."""
    out = []
    for k, L in enumerate(layers):
        w = L.w_eff()
        if not L.host_bias:
            if np.any(w % 64):
                out.append(f"layer {k}: W_eff not a multiple of 64 (netx weights are W_eff/64 integers)")
            w64 = w // 64
            if not w64.any():
                out.append(f"layer {k}: all-zero weight matrix (netx optimize_weight_bits divides by 0)")
            elif w64.max() < 0:
                out.append(f"layer {k}: all weights negative (netx INHIBITORY mode is lossy)")
            elif w64.min() < 0 and (w64.max() > 254 or w64.min() < -256):
                out.append(f"layer {k}: mixed-sign W_eff/64 outside [-256, 254] (netx clips)")
            elif w64.min() >= 0 and w64.max() > 255:
                out.append(f"layer {k}: excitatory W_eff/64 above 255 (netx zeroes it)")
            if (np.maximum(w, 0).sum(axis=1) >= 1 << 21).any() or (np.minimum(w, 0).sum(axis=1) < -(1 << 21)).any():
                out.append(f"layer {k}: q can leave [-2^21, 2^21) (Loihi wraps q at 21 bits, Lava does not)")
        if np.any(L.bias() % 64):
            out.append(f"layer {k}: bias not a multiple of 64 (netx fixes bias_exp = 6)")
        if np.any(L.refract_delay != 1):
            out.append(f"layer {k}: refract_delay > 1 (Lava's bit-accurate LIF has no refractory period)")
        negative_drive = (not L.host_bias and (w < 0).any()) or (L.bias() < 0).any()
        if L.vmax != V_LIMIT or (L.vmin != -V_LIMIT and negative_drive):
            out.append(f"layer {k}: vmin/vmax not +-(2^23 - 1) and reachable (Lava always clips at +-(2^23 - 1))")
    return out


def wrap_risks(layers):
    """Conservative: layers whose u or u + bias may reach +-2^23, where Loihi 1 and Lava wrap
    differently (Loihi wraps u + bias, Lava does not; u's edge is >= 2^23 vs > 2^23). The
    bound is the geometric series |u| <= max|q| * 4096 / (decay_u + 1)."""
    out = []
    for k, L in enumerate(layers):
        w = L.w_eff()
        q_max = np.maximum(np.maximum(w, 0).sum(axis=1), -np.minimum(w, 0).sum(axis=1))
        u_max = q_max * 4096 // (L.decay_u + 1)
        if L.host_bias:
            u_max = np.zeros_like(u_max)
        if (u_max + np.abs(L.bias()) >= 1 << 23).any():
            out.append(f"layer {k}: u + bias may reach 2^23 (Loihi wraps it, Lava does not)")
    return out


def _str(g, key, value):
    g.create_dataset(key, (1,), "S10", [value.encode("ascii")])  # as lava-dl's slayer writes it


def _scalar_or_vector(values):
    values = np.asarray(values, dtype=np.int64)
    return values[0] if np.all(values == values[0]) else values


def to_netx(layers, path):
    """Write the layers as a netx HDF5 file (the field mapping of the report). A bias that is
    not a multiple of 64 is written truncated toward zero; pass it at run time instead."""
    n_in = layers[0].mant.shape[1]
    with h5py.File(path, "w") as f:
        top = f.create_group("layer")
        k0 = 0
        if not layers[0].host_bias:
            g = top.create_group("0")
            _str(g, "type", "input")
            g.create_dataset("shape", data=np.array([n_in], dtype=np.int64))
            k0 = 1
        for k, L in enumerate(layers):
            g = top.create_group(str(k + k0))
            _str(g, "type", "input" if L.host_bias else "dense")
            g.create_dataset("shape", data=np.array([L.n], dtype=np.int64))
            if not L.host_bias:
                g.create_dataset("weight", data=(L.w_eff() // 64).astype(np.int32))
                g.create_dataset("bias", data=np.trunc(L.bias() / 64).astype(np.int32))
            n = g.create_group("neuron")
            _str(n, "type", "CUBA")
            n.create_dataset("iDecay", data=_scalar_or_vector(L.decay_u + 1))
            n.create_dataset("vDecay", data=_scalar_or_vector(L.decay_v))
            n.create_dataset("vThMant", data=_scalar_or_vector(L.vth_mant))
            n.create_dataset("refDelay", data=_scalar_or_vector(L.refract_delay))
        sim = f.create_group("simulation")
        sim.create_dataset("Ts", data=1)
        sim.create_dataset("tSample", data=0)


def run_lava(layers, steps, in_spikes, workdir, name):
    path = os.path.join(workdir, f"{name}.h5")
    to_netx(layers, path)
    bias = {}
    if layers[0].host_bias:  # netx ignores an input layer's bias dataset: set it at run time
        bias[0] = (layers[0].bias() // 64).tolist()
        in_spikes = []
    return run_netx.run(path, steps, in_spikes, bias)


# --------------------------------------------------------------------------------------------
# Cases
# --------------------------------------------------------------------------------------------


def compare(ours, lava):
    """First (layer, step, field) where they differ, or None."""
    if len(ours) != len(lava["layers"]):
        return f"{len(ours)} layers vs {len(lava['layers'])} blocks"
    for k, (a, b) in enumerate(zip(ours, lava["layers"])):
        for key in ("spikes", "u", "v"):
            if len(a[key]) != len(b[key]):
                return f"layer {k} {key}: {len(a[key])} steps vs {len(b[key])}"
            for t, (x, y) in enumerate(zip(a[key], b[key])):
                if x != y:
                    return f"layer {k} step {t} {key}: ours {x} lava {y}"
    return None


def random_spikes(rng, n, steps, p):
    return [np.flatnonzero(rng.random(n) < p).tolist() for _ in range(steps)]


GOLDEN1 = dict(  # LOIHI.md §10.1 / shared/reference/loihi/golden-trace.json
    u=[0, 12800, 22400, 29600, 22200, 16650, 12487, 9365, 7023, 5267, 3950, 2962],
    v=[0, 12800, 0, 0, 22200, 0, 12487, 20602, 25562, 0, 3950, 6516],
    spikes=[2, 3, 5, 9],
)


def case_golden(workdir):
    layers = [Layer([[200]], decay_u=1023, decay_v=410, vth_mant=400)]
    ours = simulate(layers, 12, [[0], [0], [0]])
    assert [x[0] for x in ours[0]["u"]] == GOLDEN1["u"], "reference model vs golden u"
    assert [x[0] for x in ours[0]["v"]] == GOLDEN1["v"], "reference model vs golden v"
    assert [t for t, s in enumerate(ours[0]["spikes"]) if s] == GOLDEN1["spikes"]
    return layers, 12, [[0], [0], [0]], ours


def case_3_4_2(workdir):
    rng = np.random.default_rng(7)
    l1 = Layer([[120, -60, 34], [-254, 200, 90], [64, 64, 64], [0, -100, 254]], wgt_exp=0,
               decay_u=1023, decay_v=410, vth_mant=[300, 300, 300, 300], bias_mant=[64, -128, 0, 4032],
               bias_exp=[0, 0, 3, 0])
    l2 = Layer([[100, -50, 127, -128], [-20, 60, 2, 110]], wgt_exp=1, decay_u=3000,
               decay_v=100, vth_mant=420, bias_mant=[-16, 8], bias_exp=[2, 3])
    spikes = random_spikes(rng, 3, 48, 0.5)
    return [l1, l2], 50, spikes, None


def case_deep_per_neuron(workdir):
    """4 layers, per-neuron decays and thresholds, wgt_exp -1/0/2, vmin = 0 harmless because
    every weight and bias is >= 0."""
    rng = np.random.default_rng(11)
    l1 = Layer(2 * rng.integers(0, 128, (6, 5)), wgt_exp=-1, decay_u=rng.integers(0, 4096, 6),
               decay_v=rng.integers(0, 800, 6), vth_mant=rng.integers(50, 400, 6), vmin=0)
    l2 = Layer(rng.integers(0, 64, (4, 6)), wgt_exp=2, decay_u=4095, decay_v=rng.integers(0, 4096, 4),
               vth_mant=rng.integers(100, 900, 4), bias_mant=rng.integers(0, 64, 4), bias_exp=6, vmin=0)
    l3 = Layer(2 * rng.integers(-127, 128, (3, 4)), wgt_exp=0, decay_u=[4095, 2047, 0],
               decay_v=[0, 410, 4095], vth_mant=[131071, 200, 100])  # neuron 0: accumulator readout
    return [l1, l2, l3], 60, random_spikes(rng, 5, 60, 0.6), None


def case_bias_input(workdir):
    """s2act's bias-encoded input: input compartments driven by bias only, then a dense layer."""
    inp = Layer(np.zeros((3, 1), np.int64), decay_u=4095, decay_v=[0, 200, 0],
                vth_mant=[100, 100, 50], bias_mant=[1024, 3008, -640], bias_exp=[0, 0, 1],
                host_bias=True)  # biases 1024, 3008, -1280: multiples of 64
    l1 = Layer([[100, -40, 30], [20, 20, 20]], decay_u=1023, decay_v=410, vth_mant=[150, 80])
    return [inp, l1], 40, [], None


def case_refractory(workdir):
    """LOIHI.md §10.2 (refract_delay 3): Lava ignores refDelay, so it matches refract_delay 1."""
    layers = [Layer([[200]], decay_u=1023, decay_v=410, vth_mant=400, refract_delay=3)]
    spikes = [[0]] * 11
    ours = simulate(layers, 12, spikes)
    assert [t for t, s in enumerate(ours[0]["spikes"]) if s] == [2, 5, 8, 11], "golden vector 2"
    return layers, 12, spikes, "lava"


def case_vmin_zero(workdir):
    """vmin = 0 (s2act's spiking layers): Loihi holds v at 0, Lava lets it go negative."""
    layers = [Layer([[200, -250]], decay_u=1023, decay_v=410, vth_mant=400, vmin=0)]
    spikes = [[1], [1], [0], [0], [0], [1], [0], [0], [0], [0]] + [[0]] * 10
    return layers, 22, spikes, "lava"


def case_q_wrap(workdir):
    """130 synapses of 254 fire together: q = 2,113,280 >= 2^21 wraps on Loihi, not in Lava."""
    layers = [Layer([[254] * 130], decay_u=4095, decay_v=4095, vth_mant=131071)]
    return layers, 4, [list(range(130))], "lava"


def case_u2_wrap(workdir):
    """u near 2^23 plus a large bias: Loihi wraps u + bias at 24 bits, Lava adds bias to v and
    clips, and both wrap u itself the same way (one wrap, away from the +-2^23 edge)."""
    layers = [Layer([[254] * 122], decay_u=0, decay_v=4095, vth_mant=131071, bias_mant=4095,
                    bias_exp=7)]
    return layers, 8, [list(range(122))] * 8, "lava"


def case_all_negative(workdir):
    """An all-negative weight matrix: netx picks INHIBITORY mode and can lose bits: W_eff/64 of
    [-1, -2] is delivered as [-1, -1] (-2 << 7 = -256 is clipped to -255, then truncated)."""
    layers = [Layer([[-1], [-2]], decay_u=4095, decay_v=0, vth_mant=100)]
    return layers, 4, [[0], [0]], "all-negative"


CASES = [
    ("golden-1x1", case_golden, "match"),
    ("dense-3-4-2", case_3_4_2, "match"),
    ("deep-per-neuron", case_deep_per_neuron, "match"),
    ("bias-input", case_bias_input, "match"),
    ("refractory-3", case_refractory, "differs"),
    ("vmin-0", case_vmin_zero, "differs"),
    ("q-wrap-21bit", case_q_wrap, "differs"),
    ("u-plus-bias-wrap", case_u2_wrap, "differs"),
    ("all-negative-weights", case_all_negative, "differs"),
]


def check(name, fn, kind, workdir):
    layers, steps, spikes, extra = fn(workdir)
    problems = carry_problems(layers)
    risks = wrap_risks(layers)
    ours = simulate(layers, steps, spikes)
    lava = run_lava(layers, steps, spikes, workdir, name)
    diff = compare(ours, lava)
    n_spikes = sum(len(s) for L in lava["layers"] for s in L["spikes"])
    if kind == "match":
        if problems:
            return False, f"carry_problems flagged a match case: {problems}"
        note = f"; wrap risk flagged but not hit: {len(risks)} layer(s)" if risks else ""
        if diff:
            return False, f"Lava differs from Loihi 1: {diff}"
        return True, f"identical u, v, spikes ({len(layers)} layers, {steps} steps, {n_spikes} spikes){note}"
    # "differs": Loihi 1 must differ, and the stated Lava rule must explain it exactly
    problems += risks
    if not problems:
        return False, "carry_problems did not flag it"
    if diff is None:
        return False, "expected a difference, found none (the case does not exercise it)"
    if extra == "all-negative":
        w = np.asarray(lava_effective_weights(layers[0]))
        substitute = copy.copy(layers[0])
        substitute.mant, substitute.wgt_exp = w, np.zeros_like(w)
        explained = simulate([substitute] + layers[1:], steps, spikes)
        why = f"netx delivers W_eff/64 {w.ravel().tolist()} for {(layers[0].w_eff() // 64).ravel().tolist()}"
    else:
        explained = simulate(layers, steps, spikes, variant="lava")
        why = "Lava's rules explain it"
    residual = compare(explained, lava)
    if residual:
        return False, f"differs as expected ({diff}) but not as explained: {residual}"
    return True, f"differs ({diff}); {why}; flagged: {problems[0]}"


def lava_effective_weights(layer):
    """What netx's Dense block delivers per spike, in units of 64 (utils.py:80-158 and
    weightutils.py clip/truncate, then PyDenseModelBitAcc's shift)."""
    from lava.lib.dl.netx.utils import optimize_weight_bits
    from lava.utils.weightutils import SignMode, clip_weights, truncate_weights

    w, bits, exp, mode = optimize_weight_bits(layer.w_eff() // 64)
    mode = SignMode(int(mode))
    w = truncate_weights(clip_weights(w, mode, num_bits=8), mode, bits)
    return (w << exp) if exp > 0 else (w >> -exp)


def weight_path_fuzz(workdir, trials=20000):
    """netx's weight path (optimize_weight_bits, clip, truncate, Dense's shift) on random integer
    matrices: exact for every mixed-sign matrix in [-256, 254] and every non-negative one in
    [0, 255]; all-negative matrices are only counted (they are flagged as not carryable)."""
    from lava.lib.dl.netx.utils import optimize_weight_bits
    from lava.utils.weightutils import SignMode, clip_weights, truncate_weights

    rng = np.random.default_rng(3)
    seen, bad = {}, {}
    for trial in range(trials):
        shape = (int(rng.integers(1, 7)), int(rng.integers(1, 7)))
        lo, hi = [(-256, 255), (0, 256), (-255, 0), (-256, 1)][trial % 4]
        w = rng.integers(lo, hi, shape) // (1 << int(rng.integers(0, 8)))
        w = np.clip(w, -256, 254 if w.min() < 0 else 255)
        if not w.any():
            continue
        kind = "all-negative" if w.max() < 0 else ("excitatory" if w.min() >= 0 else "mixed")
        seen[kind] = seen.get(kind, 0) + 1
        spk = rng.integers(0, 2, shape[1]).astype(bool)
        w2, bits, exp, mode = optimize_weight_bits(w.copy())
        mode = SignMode(int(mode))
        acc = truncate_weights(clip_weights(w2, mode, num_bits=8), mode, bits)[:, spk].sum(axis=1)
        got = (acc << exp) if exp > 0 else (acc >> -exp)
        if not np.array_equal(got, w[:, spk].sum(axis=1)):
            bad[kind] = bad.get(kind, 0) + 1
    ok = not bad.get("mixed") and not bad.get("excitatory")
    return ok, f"exact on {seen.get('mixed', 0)} mixed and {seen.get('excitatory', 0)} excitatory matrices; " \
        f"{bad.get('all-negative', 0)} of {seen.get('all-negative', 0)} all-negative ones lossy"


def cli_json(workdir):
    """run_netx.py as a command (JSON in, JSON out) gives what `run` gives, bias input included."""
    import json
    import subprocess

    layers, steps, _, _ = case_bias_input(workdir)
    path = os.path.join(workdir, "cli.h5")
    to_netx(layers, path)
    with open(os.path.join(workdir, "cli-in.json"), "w") as f:
        json.dump({"steps": steps, "spikes": [], "bias": {"0": (layers[0].bias() // 64).tolist()}}, f)
    out = os.path.join(workdir, "cli-out.json")
    subprocess.run([sys.executable, os.path.join(HERE, "run_netx.py"), path,
                    os.path.join(workdir, "cli-in.json"), out, "--timeout", "300"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open(out) as f:
        got = json.load(f)
    diff = compare(simulate(layers, steps, []), got)
    if diff:
        return False, f"command output differs from Loihi 1: {diff}"
    if got["spikes"] != got["layers"][-1]["spikes"] or [L["h5_layer"] for L in got["layers"]] != [0, 1]:
        return False, "output JSON shape is off"
    return True, f"JSON round trip identical ({steps} steps)"


def bias_exp_override(workdir):
    """Biases that are not multiples of 64 (which the file cannot hold: bias_exp is fixed at 6)
    are carried by run_netx's run-time bias/bias_exp override: Lava's LIF keeps a per-neuron
    bias_exp Var and computes bias_mant << bias_exp like Loihi."""
    layers = [Layer([[120, -60], [30, 90], [-254, 254]], decay_u=1023, decay_v=410, vth_mant=200,
                    bias_mant=[1, -4095, 4095], bias_exp=[0, 3, 7]),
              Layer([[100, -100, 50]], decay_u=4095, decay_v=200, vth_mant=90, bias_mant=-77)]
    problems = carry_problems(layers)
    if not any("bias not a multiple of 64" in p for p in problems):
        return False, f"carry_problems missed the bias: {problems}"
    path = os.path.join(workdir, "bias-exp.h5")
    to_netx(layers, path)
    override = {}
    for k, L in enumerate(layers):
        override[("bias_mant", k)] = L.bias_mant.tolist()
        override[("bias_exp", k)] = L.bias_exp.tolist()
    rng = np.random.default_rng(5)
    spikes = random_spikes(rng, 2, 40, 0.5)
    diff = compare(simulate(layers, 40, spikes), run_netx.run(path, 40, spikes, override))
    if diff:
        return False, f"differs with the override: {diff}"
    return True, "identical u, v, spikes with biasMant/biasExp set at run time (biases 1, -32760, 524160, -77)"


SPECIAL = [("weight-path-fuzz", weight_path_fuzz), ("cli-json", cli_json), ("bias-exp-override", bias_exp_override)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-k", help="run only cases whose name contains this")
    ap.add_argument("--keep", help="write the .h5 files here and keep them")
    args = ap.parse_args()
    passed = failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or tmp
        os.makedirs(workdir, exist_ok=True)
        for name, fn, kind in CASES:
            if args.k and args.k not in name:
                continue
            try:
                ok, msg = check(name, fn, kind, workdir)
            except Exception as e:  # a crash is a failed case, not a crashed suite
                ok, msg = False, f"{type(e).__name__}: {e}"
            passed += ok
            failed += not ok
            print(f"{'ok  ' if ok else 'FAIL'} {name} [{kind}]: {msg}", flush=True)
        for name, fn in SPECIAL:
            if args.k and args.k not in name:
                continue
            try:
                ok, msg = fn(workdir)
            except Exception as e:
                ok, msg = False, f"{type(e).__name__}: {e}"
            passed += ok
            failed += not ok
            print(f"{'ok  ' if ok else 'FAIL'} {name}: {msg}", flush=True)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
