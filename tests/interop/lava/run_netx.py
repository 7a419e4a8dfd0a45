#!/usr/bin/env python3
"""Run a lava-dl netx HDF5 network on Lava's bit-accurate CPU models and record every step.

Usage: run_netx.py NET.h5 INPUT.json OUTPUT.json

INPUT.json:  {"steps": N, "spikes": [[channels spiking at step 0], [at step 1], ...],
              "bias": {"K": [bias of each neuron of block K], ...},
              "bias_exp": {"K": [bias exponent of each neuron of block K], ...}}
             spikes: input spikes into the network's input port; fewer than N lists means no
             input in the remaining steps; channels index the flattened input shape.
             bias (optional): replaces block K's bias mantissas for the whole run, in netx units
             (the LIF adds bias << 6 to v every step), K a block index as in "layers" below.
             This is how a bias-encoded input (s2act's rate / host-affine encodings) enters: netx
             ignores an `input` layer's `bias` dataset, and an `input` layer with a `neuron`
             group has no working input port, so with such a layer "spikes" must be empty.
             bias_exp (optional): replaces block K's bias exponents (netx fixes them at 6,
             hdf5.py:158); with it, "bias" takes Loihi's own biasMant/biasExp pair, so a bias
             that is not a multiple of 64 is carried too (the LIF adds biasMant << biasExp).
OUTPUT.json: {"steps": N,
              "spikes": [[neurons of the last block spiking at step t] for t in 0..N-1],
              "layers": [{"h5_layer": index under /layer, "type": "Dense" or "Input", "size",
                          "u": [[u of each neuron after step t] for each t],
                          "v": [[v after step t, after the reset] ...],
                          "spikes": [[neurons spiking at step t] ...]} for each block]}

It runs in the interop venv (`python3 tests/interop/setup.py lava`), under
Loihi2SimCfg(select_tag="fixed_pt"), i.e. PyLifModelBitAcc and PyDenseModelBitAcc, for exactly N
steps. Steps are 0-based here; Lava's own counter is 1-based (`time_step` = t + 1).

Line-up (checked by selfcheck.py): the RingBuffer source sends column t at step t; a netx
dense block's synapse sends at step t what it accumulated at step t-1, so an input spike at
step t enters the first dense layer's u at step t+1, and a spike of block k at step t enters
block k+1's u at step t+1 - one step per hop, exactly as the s2act simulator (host spikes arrive
one step later, LOIHI.md §4.6). The recorded u, v and spikes of step t are those after the
update of step t (v after the reset), the convention of LOIHI.md §10's golden traces; with no
offset, they compare index for index with the simulator's step t. A netx `input` layer WITH a
`neuron` group becomes block 0, a LIF with no synapse whose input port netx never wires
(blocks/process.py:104); it is driven only by its bias (INPUT.json "bias"), from step 0, like a
bias-encoded input compartment, and its spikes reach block 1 one step later.

`layers` holds the blocks that netx created (one per `dense` layer, plus an `input` layer that
has a neuron group), in file order. Pass --no-probe-state to record spikes only.
"""
import argparse
import json
import os
import sys
import threading
import types

import numpy as np


def _import_netx():
    """Imports lava.lib.dl.netx.hdf5; without torch, stubs the two torch-only modules it pulls.

    netx/__init__.py imports sequential_modules (torch) and hdf5.py imports
    lava.lib.dl.slayer.neuron.rf (the torch training library) for RF neurons only. CUBA and
    dense layers use neither, so a venv without torch still runs them with these stubs.
    """
    try:
        import torch  # noqa: F401
    except ImportError:

        def _no_torch(*_args, **_kwargs):
            raise RuntimeError("this netx feature needs torch, which this venv lacks")

        for name in ("lava.lib.dl.slayer", "lava.lib.dl.slayer.neuron"):
            mod = types.ModuleType(name)
            mod.__path__ = []
            sys.modules.setdefault(name, mod)
        rf = types.ModuleType("lava.lib.dl.slayer.neuron.rf")
        rf.neuron_params = _no_torch
        sys.modules.setdefault("lava.lib.dl.slayer.neuron.rf", rf)
        seq = types.ModuleType("lava.lib.dl.netx.sequential_modules")
        # Lava's compiler calls inspect.getfile() on every module beside a Process's module
        # (compiler_graphs.py:867), so the stub needs a file; it then execs the real file,
        # fails on torch, and only warns.
        seq.__file__ = next(
            (os.path.join(p, "lava", "lib", "dl", "netx", "sequential_modules.py") for p in sys.path
             if os.path.exists(os.path.join(p, "lava", "lib", "dl", "netx", "sequential_modules.py"))),
            __file__,
        )
        sys.modules.setdefault("lava.lib.dl.netx.sequential_modules", seq)
    import contextlib

    with contextlib.redirect_stdout(sys.stderr):  # slayer prints a Prophesee warning on import
        from lava.lib.dl.netx import hdf5

    return hdf5


def read_input(path):
    with open(path) as f:
        spec = json.load(f)
    steps = int(spec["steps"])
    spikes = spec.get("spikes", [])
    bias = {("bias_mant", int(k)): v for k, v in spec.get("bias", {}).items()}
    bias.update({("bias_exp", int(k)): v for k, v in spec.get("bias_exp", {}).items()})
    if steps < 0:
        sys.exit(f"run_netx.py: steps must be >= 0, got {steps}")
    if len(spikes) > steps:
        sys.exit(f"run_netx.py: {len(spikes)} spike lists for {steps} steps")
    return steps, spikes, bias


def block_layer_ids(net_path):
    """The /layer index of each block netx creates (`input` with a neuron, dense, conv), after
    checking the dtypes that make Lava fail late: a float neuron parameter (iDecay, vDecay,
    vThMant) deadlocks Lava's runtime, a float `shape` breaks netx's table printer, and a
    non-integral float weight or bias would be truncated silently (utils.py:68 astype(int))."""
    import h5py

    def check(path, ds, integral_floats_ok):
        kind = ds.dtype.kind
        if kind in "iub":
            return
        if kind == "f" and integral_floats_ok and np.all(np.mod(ds[()], 1) == 0):
            return
        sys.exit(f"run_netx.py: {path} has dtype {ds.dtype}; netx needs integers there")

    ids = []
    with h5py.File(net_path, "r") as f:
        layers = f["layer"]
        for i in sorted((int(k) for k in layers.keys())):
            g = layers[str(i)]
            raw = g["type"][()]
            kind = (raw[0] if getattr(raw, "shape", ()) else raw)
            kind = kind.decode("ascii") if isinstance(kind, bytes) else str(kind)
            for key in ("shape", "weight", "bias", "delay"):
                if key in g and isinstance(g[key], h5py.Dataset):
                    check(f"/layer/{i}/{key}", g[key], key in ("weight", "bias"))
            if "neuron" in g:
                for key, ds in g["neuron"].items():
                    if key != "type" and isinstance(ds, h5py.Dataset):
                        check(f"/layer/{i}/neuron/{key}", ds, False)
            if kind in ("dense", "dense_rec", "dense_comp", "conv") or (kind == "input" and "neuron" in g):
                ids.append(i)
    return ids


def run(net_path, steps, spikes, bias=None, probe_state=True):
    hdf5 = _import_netx()
    from lava.magma.core.run_conditions import RunSteps
    from lava.magma.core.run_configs import Loihi2SimCfg
    from lava.proc.io.source import RingBuffer
    from lava.proc.monitor.process import Monitor

    h5_ids = block_layer_ids(net_path)
    net = hdf5.Network(net_config=net_path)
    blocks = list(net.layers)
    if len(h5_ids) != len(blocks):
        h5_ids = [None] * len(blocks)
    in_shape = tuple(net.inp.shape)
    n_in = int(np.prod(in_shape))
    bias_input = bool(blocks) and type(blocks[0]).__name__ == "Input"

    for key, values in (bias or {}).items():
        var, k = key if isinstance(key, tuple) else ("bias_mant", key)
        if not 0 <= k < len(blocks):
            sys.exit(f"run_netx.py: {var} for block {k}, but the network has {len(blocks)} blocks")
        target = getattr(blocks[k].neuron, var)
        arr = np.asarray(values, dtype=np.int64).reshape(target.shape)
        target.init = arr.astype(np.int32)

    def blank_layer(block, h5_id):
        size = int(np.prod(block.neuron.s_out.shape))
        rec = {"h5_layer": h5_id, "type": type(block).__name__, "size": size, "spikes": []}
        if probe_state:
            rec["u"], rec["v"] = [], []
        return rec

    layers = [blank_layer(b, i) for b, i in zip(blocks, h5_ids)]
    if steps == 0:
        net.net_config.f.close()
        return {"steps": 0, "spikes": [], "layers": layers}
    if bias_input and any(spikes):
        sys.exit("run_netx.py: the network starts with an `input` layer that has a neuron group; "
                 "netx gives it no input port, so drive it through INPUT.json \"bias\" only")

    # One column per step: RingBuffer sends column (time_step - 1) % steps, so it never wraps.
    data = np.zeros((n_in, steps), dtype=np.int32)
    for t, chans in enumerate(spikes):
        for c in chans:
            if not 0 <= int(c) < n_in:
                sys.exit(f"run_netx.py: input channel {c} at step {t} outside 0..{n_in - 1}")
            data[int(c), t] = 1
    if not bias_input:
        source = RingBuffer(data=data.reshape(in_shape + (steps,)))
        source.s_out.connect(net.inp)

    monitors = []
    for block in blocks:
        targets = [("spikes", block.neuron.s_out)]
        if probe_state:
            targets += [("u", block.neuron.u), ("v", block.neuron.v)]
        for key, target in targets:
            mon = Monitor()
            mon.probe(target=target, num_steps=steps)
            monitors.append((key, mon, target))

    run_cfg = Loihi2SimCfg(select_tag="fixed_pt")
    try:
        net.run(condition=RunSteps(num_steps=steps), run_cfg=run_cfg)
        recorded = {}
        for key, mon, target in monitors:
            data_by_proc = mon.get_data()
            (by_var,) = data_by_proc.values()
            (arr,) = by_var.values()
            recorded[(id(target), key)] = np.asarray(arr).reshape(steps, -1)
    finally:
        net.stop()
        net.net_config.f.close()  # NetDict leaves the HDF5 file open

    for block, rec in zip(blocks, layers):
        s = recorded[(id(block.neuron.s_out), "spikes")]
        rec["spikes"] = [np.flatnonzero(row).tolist() for row in s]
        if probe_state:
            rec["u"] = recorded[(id(block.neuron.u), "u")].astype(np.int64).tolist()
            rec["v"] = recorded[(id(block.neuron.v), "v")].astype(np.int64).tolist()
    out_spikes = layers[-1]["spikes"] if layers else []
    return {"steps": steps, "spikes": out_spikes, "layers": layers}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("net")
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--no-probe-state", action="store_true", help="record spikes only")
    ap.add_argument("--timeout", type=float, default=900,
                    help="seconds before giving up (an exception inside a Lava process can leave "
                         "the runtime waiting forever); default 900")
    args = ap.parse_args(argv)
    if args.timeout > 0:
        def _give_up():
            sys.stderr.write(f"run_netx.py: no result after {args.timeout:g} s; giving up\n")
            sys.stderr.flush()
            os._exit(124)

        watchdog = threading.Timer(args.timeout, _give_up)
        watchdog.daemon = True
        watchdog.start()
    steps, spikes, bias = read_input(args.input)
    result = run(os.path.abspath(args.net), steps, spikes, bias, probe_state=not args.no_probe_state)
    with open(args.output, "w") as f:
        json.dump(result, f)
    # Lava leaves non-daemon threads and processes behind on some failures; the result is written.
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
