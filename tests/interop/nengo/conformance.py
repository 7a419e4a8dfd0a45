"""Conformance runner: spike counts of s2act programs on nengo-loihi 1.1.0's emulator.

stdin: {"cases": [{"program": PROGRAM, "bias": [[int, ...] per core] or null,
                   "inject": [[step, core_id, axon], ...], "steps": N}, ...]}
stdout: {"results": [[{"spikes": [...], "v": [...], "u": [...]} per core] per case]}

See loihi_program.py for how the integer parameters are handed to nengo-loihi.
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import loihi_program  # noqa: E402


def main():
    request = json.load(sys.stdin)
    results = []
    for case in request["cases"]:
        inject = [tuple(x) for x in case.get("inject", [])]
        results.append(loihi_program.run(case["program"], case["steps"], bias=case.get("bias"), inject=inject))
    json.dump({"results": results}, sys.stdout)


if __name__ == "__main__":
    main()
