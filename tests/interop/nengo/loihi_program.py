"""Run an s2act placement program on nengo-loihi 1.1.0's integer emulator.

The program JSON (ir/src/program.rs) is translated into raw nengo-loihi objects, the way
nengo-loihi's own emulator tests build models (emulator/tests/test_interface.py), without
any of nengo's float-to-integer discretization:

* every core becomes one `LoihiBlock`; its `Compartment` gets integer arrays (int32) for
  `vth = vth_mant << 6`, `bias = bias_mant << bias_exp` (or the biases the caller passes,
  i.e. the host's input writes), `decay_u`, `decay_v`, `refract_delay`, and the core's
  `vmin = -2**neg_vm_limit + 1` (0 for 0) and `vmax = 2**(9 + 2 * pos_vm_limit) - 1`, with
  `scale_u = scale_v = False` and noise off, so the emulator applies the integer update of
  LOIHI.md section 4.2 to exactly these numbers;
* every core's input axons become one `Synapse` whose axon `i` has the integer weights
  `wgt_mant * 2**(6 + wgt_exp)` (computed here from the program's mantissas and exponents,
  independently of the Rust simulator) at the listed target compartments;
* output axons become `Axon` objects from the source block to the destination synapse
  (one per destination core, more when a compartment has several axons into one core);
* host-injected spikes become a `SpikeInput`; the simulator's "inject before step k"
  (0-based, arriving at step k + 1) is nengo's `add_spikes(k + 1)` (1-based; nengo delays
  input spikes by one step).

This file uses nengo-loihi's public classes only; no nengo code is copied.
"""

import warnings

import numpy as np
from nengo_loihi.block import Axon, LoihiBlock, Synapse
from nengo_loihi.builder import Model
from nengo_loihi.emulator import EmulatorInterface
from nengo_loihi.inputs import SpikeInput


def vmin(neg_vm_limit):
    return -(2 ** min(neg_vm_limit, 23)) + 1


def vmax(pos_vm_limit):
    return 2 ** (9 + 2 * pos_vm_limit) - 1


def weight(mant, exp):
    shift = 6 + exp
    return mant << shift if shift >= 0 else mant >> -shift


def targets(synapses):
    if synapses["kind"] == "dense":
        return [synapses["base"] + i for i in range(len(synapses["wgt_mant"]))]
    return list(synapses["targets"])


def build(program, bias=None, inject=()):
    """A nengo-loihi `Model` for `program`.

    `bias`: optional per-core lists of integer biases that replace the program's (the
    host's input writes). `inject`: `(step, core_id, axon)` host spikes, 0-based steps.
    """
    model = Model()
    cores = program["cores"]
    index = {core["id"]: i for i, core in enumerate(cores)}
    blocks, synapses = [], []
    for ci, core in enumerate(cores):
        cxs = core["compartments"]
        block = LoihiBlock(len(cxs), label="core%d" % core["id"])
        comp = block.compartment
        profiles = [core["cx_profiles"][cx["cx_profile"]] for cx in cxs]
        comp.vth = np.array([core["vth_profiles"][cx["vth_profile"]] << 6 for cx in cxs], dtype=np.int32)
        if bias is None:
            comp.bias = np.array([cx["bias_mant"] << cx["bias_exp"] for cx in cxs], dtype=np.int32)
        else:
            comp.bias = np.array(bias[ci], dtype=np.int32)
        comp.decay_u = np.array([p["decay_u"] for p in profiles], dtype=np.int32)
        comp.decay_v = np.array([p["decay_v"] for p in profiles], dtype=np.int32)
        comp.refract_delay = np.array([p["refract_delay"] for p in profiles], dtype=np.int32)
        comp.scale_u = False
        comp.scale_v = False
        comp.vmin = vmin(core["neg_vm_limit"])
        comp.vmax = vmax(core["pos_vm_limit"])
        model.add_block(block)
        blocks.append(block)
        synapse = None
        if core["input_axons"]:
            synapse = Synapse(len(core["input_axons"]), label="core%d-synapses" % core["id"])
            fmts = core["synapse_formats"]
            ws, idxs = [], []
            for axon in core["input_axons"]:
                exp = fmts[axon["format"]]["wgt_exp"]
                ws.append(np.array([[weight(m, exp) for m in axon["synapses"]["wgt_mant"]]], dtype=np.int32))
                idxs.append(np.array([targets(axon["synapses"])], dtype=np.int32))
            synapse._set_weights_indices(ws, indices=idxs, weight_dtype=np.int32, compression=0)
            block.add_synapse(synapse)
        synapses.append(synapse)
    for ci, core in enumerate(cores):
        n = len(core["compartments"])
        # One Axon object maps each compartment to at most one axon of its target synapse.
        groups = {}
        for out in core["output_axons"]:
            layers = groups.setdefault(index[out["dest_core"]], [])
            for layer in layers:
                if out["source"] not in layer:
                    layer[out["source"]] = out["dest_axon"]
                    break
            else:
                layers.append({out["source"]: out["dest_axon"]})
        for dest, layers in sorted(groups.items()):
            for layer in layers:
                axon = Axon(len(layer), label="core%d->core%d" % (core["id"], cores[dest]["id"]))
                axon.target = synapses[dest]
                cmap = np.full(n, -1, dtype=np.int32)
                for src, dest_axon in layer.items():
                    cmap[src] = dest_axon
                axon.set_compartment_axon_map(cmap)
                blocks[ci].add_axon(axon)
    if inject:
        add_host_spikes(model, cores, index, synapses, inject)
    return model


def add_host_spikes(model, cores, index, synapses, inject):
    keys = sorted({(index[c], a) for _, c, a in inject})
    neuron = {k: i for i, k in enumerate(keys)}
    spike_input = SpikeInput(len(keys), label="host")
    for dest in sorted({k[0] for k in keys}):
        axon = Axon(len(keys), label="host->core%d" % cores[dest]["id"])
        axon.target = synapses[dest]
        cmap = np.full(len(keys), -1, dtype=np.int32)
        for (d, a), i in neuron.items():
            if d == dest:
                cmap[i] = a
        axon.set_compartment_axon_map(cmap)
        spike_input.add_axon(axon)
    by_step = {}
    for step, c, a in inject:
        by_step.setdefault(step, set()).add(neuron[(index[c], a)])
    for step, idxs in sorted(by_step.items()):
        spike_input.add_spikes(step + 1, sorted(idxs))
    model.add_input(spike_input)


def run(program, steps, bias=None, inject=()):
    """Spike counts per core (lists in compartment order) after `steps` emulator steps."""
    model = build(program, bias=bias, inject=inject)
    with warnings.catch_warnings():
        # Overflow warnings are expected: some conformance networks wrap q and u on purpose.
        warnings.simplefilter("ignore")
        with EmulatorInterface(model, seed=0) as emu:
            emu.run_steps(steps)
            counts = emu.compartment.spike_count.tolist()
            voltage = emu.compartment.voltage.tolist()
            current = emu.compartment.current.tolist()
    out, start = [], 0
    for core in program["cores"]:
        n = len(core["compartments"])
        out.append({"spikes": counts[start : start + n], "v": voltage[start : start + n], "u": current[start : start + n]})
        start += n
    return out
