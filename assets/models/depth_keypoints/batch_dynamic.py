"""Makes the batch dimension of the shipped depth networks dynamic, weights untouched.

The networks were exported with a fixed batch of 1. The program runs a view's shifted crops and
its part crops through one network in a single call, which costs about a quarter less per crop on
one CPU thread than one call per crop. This script renames the first dimension of the input and
output to "N" in depth_keypoints.onnx, depth_zoom.onnx and depth_parts.onnx, checks that a batch
of crops gives exactly the outputs of the crops run one by one, and writes the new SHA-256 into
each sidecar. train.py now exports with a dynamic batch itself.

    python3 -m venv /tmp/venv-ort && /tmp/venv-ort/bin/pip install numpy==2.4.6 onnx==1.23.2 \
        onnxruntime==1.31.1
    /tmp/venv-ort/bin/python assets/models/depth_keypoints/batch_dynamic.py
"""
import hashlib
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort

HERE = os.path.dirname(os.path.abspath(__file__))
MODELS = [os.path.join(HERE, "..", d, d + ".json") for d in ("depth_keypoints", "depth_zoom", "depth_parts")]


def session(data):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(data, so, providers=["CPUExecutionProvider"])


def main():
    rng = np.random.default_rng(7)
    for sidecar_path in MODELS:
        with open(sidecar_path) as f:
            sidecar = json.load(f)
        path = os.path.join(os.path.dirname(sidecar_path), sidecar["file"])
        before = open(path, "rb").read()
        model = onnx.load_from_string(before)
        dims = [model.graph.input[0].type.tensor_type.shape.dim[0]]
        dims += [o.type.tensor_type.shape.dim[0] for o in model.graph.output]
        already = all(d.dim_param == "N" for d in dims)
        if not already:
            for d in dims:
                if d.dim_value not in (0, 1):
                    sys.exit(f"{path}: batch dimension {d.dim_value}, expected 1")
                d.Clear()
                d.dim_param = "N"
            onnx.checker.check_model(model)
        # A file already made dynamic is checked again but not rewritten, so a second run
        # leaves it (and its checksum) as it is.
        after = before if already else model.SerializeToString()
        # A batch must give what the crops give one by one, to the bit.
        name = model.graph.input[0].name
        shape = [d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim[1:]]
        lo, hi = sidecar["input"]["range"]
        x = rng.uniform(lo, hi, size=[4, *shape]).astype(np.float32)
        one, many = session(before), session(after)
        single = np.concatenate([one.run(None, {name: x[i : i + 1]})[0] for i in range(4)])
        batched = many.run(None, {name: x})[0]
        diff = float(np.abs(single - batched).max())
        if diff > 0.0:
            sys.exit(f"{path}: a batch differs from single runs by {diff}")
        if not already:
            with open(path, "wb") as f:
                f.write(after)
        sidecar["sha256"] = hashlib.sha256(after).hexdigest()
        with open(sidecar_path, "w") as f:
            json.dump(sidecar, f, indent=1)
            f.write("\n")
        print(f"{path}: batch dynamic, identical to single runs, sha256 {sidecar['sha256']}")


if __name__ == "__main__":
    main()
