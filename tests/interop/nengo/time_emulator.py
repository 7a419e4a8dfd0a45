"""Times nengo-loihi 1.1.0's emulator on an s2act program (the speed comparison of the
runtime bench and of `s2act run --compare-nengo`).

stdin: {"program": PROGRAM, "bias": [[int, ...] per core] or null, "steps": N}
stdout: {"steps": N, "seconds": S, "steps_per_s": N / S, "spikes": total spikes,
         "build_seconds": model and emulator construction time}

The emulator runs N steps in one go with the biases fixed (the host writes of one
observation); model construction is timed separately and not counted in steps_per_s.
"""

import json
import os
import sys
import time
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import loihi_program  # noqa: E402
from nengo_loihi.emulator import EmulatorInterface  # noqa: E402


def main():
    request = json.load(sys.stdin)
    steps = int(request["steps"])
    t0 = time.perf_counter()
    model = loihi_program.build(request["program"], bias=request.get("bias"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with EmulatorInterface(model, seed=0) as emu:
            t1 = time.perf_counter()
            emu.run_steps(steps)
            t2 = time.perf_counter()
            spikes = int(emu.compartment.spike_count.sum())
    json.dump(
        {"steps": steps, "seconds": t2 - t1, "steps_per_s": steps / (t2 - t1), "spikes": spikes, "build_seconds": t1 - t0},
        sys.stdout,
    )


if __name__ == "__main__":
    main()
