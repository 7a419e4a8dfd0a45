"""Run ONNX models with onnxruntime: reads {"model": path, "obs": [[...], ...]} lines from
stdin (JSON, one request per line) and prints {"outputs": {name: [[...], ...]}} per line.
A request {"check": path} runs onnx.checker (full_check) and prints {"ok": true} or the error."""
import json
import sys

import numpy as np
import onnx
import onnxruntime as ort

for line in sys.stdin:
    req = json.loads(line)
    if "check" in req:
        try:
            onnx.checker.check_model(onnx.load(req["check"]), full_check=True)
            print(json.dumps({"ok": True}))
        except Exception as e:  # reported to the Rust test, which fails with it
            print(json.dumps({"ok": False, "error": str(e)}))
        continue
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(req["model"], opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    x = np.asarray(req["obs"], dtype=np.float32)
    shape = req.get("shape")
    if shape:
        x = x.reshape([len(req["obs"])] + shape)
    outs = sess.run(None, {inp.name: x})
    names = [o.name for o in sess.get_outputs()]
    print(json.dumps({"outputs": {n: o.reshape(len(req["obs"]), -1).astype(np.float64).tolist() for n, o in zip(names, outs)}}))
    sys.stdout.flush()
