#!/usr/bin/env python3
"""Check the converted MoveNet ONNX against the original tfjs graph run in TensorFlow.

Usage: python verify.py ONNX SRC_MODEL_JSON [IMAGE_PNG] [--bench]

* loads the ONNX with onnxruntime, checks input/output names, dtypes and shapes;
* rebuilds the original graph from the tfjs model.json + .bin (fp16 weights expanded to fp32, exactly
  as tfjs does) as a TF GraphDef and runs it with TensorFlow on the same inputs;
* inputs: the image (resized to 192x192, RGB 0..255) if given, and 3 seeded random images;
  reports max |ONNX - TF| and fails above 1e-3 on the image;
* --bench: mean latency over 50 calls with 1 and with 2 intra-op threads.
"""
import json
import os
import sys
import time

import numpy as np

sys.dont_write_bytecode = True  # no __pycache__ in the assets folder
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from convert import INPUT_SHAPE, OUTPUT_SHAPE  # noqa: E402

JOINTS = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
          "right_knee", "left_ankle", "right_ankle"]
TOL = 1e-3


def read_weights(model, model_dir):
    data = b"".join(open(os.path.join(model_dir, p), "rb").read()
                    for g in model["weightsManifest"] for p in g["paths"])
    out, off = {}, 0
    for g in model["weightsManifest"]:
        for w in g["weights"]:
            count = int(np.prod(w["shape"], dtype=np.int64))
            q = w.get("quantization")
            store = np.dtype(q["dtype"]) if q else np.dtype(w["dtype"])
            arr = np.frombuffer(data, dtype=store, count=count, offset=off)
            off += arr.nbytes
            if q:
                assert "scale" not in q, "only float16 quantization is handled"
                arr = arr.astype(w["dtype"])
            out[w["name"]] = arr.reshape(w["shape"])
    assert off == len(data), (off, len(data))
    return out


def unfuse(nodes):
    """Split tfjs fused conv nodes into plain TF ops (conv -> BiasAdd -> activation).

    `FusedDepthwiseConv2dNative` is a tfjs-only op name and `_FusedConv2D` is TF-internal, so the
    reference graph uses only the basic ops; the last op keeps the fused node's name."""
    import base64

    conv_attrs = {"_FusedConv2D": ("Conv2D", ["T", "strides", "padding", "explicit_paddings", "data_format",
                                               "dilations", "use_cudnn_on_gpu"]),
                  "FusedDepthwiseConv2dNative": ("DepthwiseConv2dNative", ["T", "strides", "padding",
                                                                           "data_format", "dilations"])}
    out = []
    for n in nodes:
        if n["op"] not in conv_attrs:
            out.append(n)
            continue
        op, keep = conv_attrs[n["op"]]
        a = n["attr"]
        fused = [base64.b64decode(x).decode() for x in a["fused_ops"]["list"].get("s", [])]
        assert fused[0] == "BiasAdd" and len(fused) <= 2 and int(a["num_args"]["i"]) == 1, (n["name"], fused)
        name = n["name"]
        x, w, b = n["input"]
        out.append({"name": name + "/unfused_conv", "op": op, "input": [x, w],
                    "attr": {k: v for k, v in a.items() if k in keep}})
        bias_name = name if len(fused) == 1 else name + "/unfused_bias"
        out.append({"name": bias_name, "op": "BiasAdd", "input": [name + "/unfused_conv", b],
                    "attr": {"T": a["T"], "data_format": a.get("data_format", {"s": "TkhXQw=="})}})
        if len(fused) == 2:
            assert fused[1] in ("Relu", "Relu6"), fused
            out.append({"name": name, "op": fused[1], "input": [bias_name], "attr": {"T": a["T"]}})
    return out


def tf_reference(src_json):
    import tensorflow as tf
    from google.protobuf import json_format

    model = json.load(open(src_json))
    weights = read_weights(model, os.path.dirname(src_json))
    topo = model["modelTopology"]
    assert not topo.get("library", {}).get("function"), "graph functions not handled"
    gd = json_format.ParseDict({"node": unfuse(topo["node"]), "versions": topo.get("versions", {})},
                               tf.compat.v1.GraphDef(), ignore_unknown_fields=True)
    for node in gd.node:
        if node.op == "Const":
            node.attr["value"].tensor.CopyFrom(tf.make_tensor_proto(weights[node.name]))
    graph = tf.Graph()
    with graph.as_default():
        tf.compat.v1.import_graph_def(gd, name="")
    sess = tf.compat.v1.Session(graph=graph)
    (iname,) = model["signature"]["inputs"]
    (oname,) = model["signature"]["outputs"]
    return lambda x: sess.run(oname, {iname: x})


def load_image(path):
    import tensorflow as tf

    img = tf.io.decode_png(open(path, "rb").read(), channels=3)
    h, w = int(img.shape[0]), int(img.shape[1])
    x = tf.image.resize(tf.cast(img, tf.float32), (192, 192), method="area", antialias=True)
    return np.round(x.numpy()).clip(0, 255).astype(np.int32)[None], (h, w)


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    bench = "--bench" in sys.argv
    if len(args) not in (2, 3):
        sys.exit(__doc__)
    onnx_path, src_json = args[0], args[1]
    image = args[2] if len(args) == 3 else None

    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = 2, 1
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    (inp,), (outp,) = sess.get_inputs(), sess.get_outputs()
    print(f"onnxruntime {ort.__version__}: input {inp.name} {inp.shape} {inp.type}; output {outp.name} {outp.shape} {outp.type}")
    assert inp.shape == INPUT_SHAPE and inp.type == "tensor(int32)", inp
    assert outp.shape == OUTPUT_SHAPE and outp.type == "tensor(float)", outp
    run_onnx = lambda x: sess.run([outp.name], {inp.name: x})[0]  # noqa: E731

    ref = tf_reference(src_json)
    cases = []
    if image:
        x, hw = load_image(image)
        cases.append((f"image {os.path.basename(image)}", x, hw))
    rng = np.random.default_rng(0)
    for k in range(3):
        cases.append((f"random #{k}", rng.integers(0, 256, INPUT_SHAPE, dtype=np.int32), None))

    ok = True
    for label, x, hw in cases:
        y, r = run_onnx(x), ref(x)
        assert y.shape == tuple(OUTPUT_SHAPE) and y.dtype == np.float32
        d = float(np.abs(y - r).max())
        in_range = bool(((y >= 0) & (y <= 1)).all())
        print(f"{label}: max|onnx-tf| = {d:.2e}, all values in [0,1]: {in_range}, "
              f"mean score {y[0, 0, :, 2].mean():.3f}")
        if hw:
            ok &= d <= TOL and in_range
            h, w = hw
            for name, (ky, kx, s) in zip(JOINTS, y[0, 0]):
                print(f"  {name:15s} x={kx * w:6.1f} y={ky * h:6.1f} score={s:.2f}")
        else:
            ok &= in_range
    if bench:
        x = cases[0][1]
        for threads in (1, 2):
            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
            s = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
            for _ in range(5):
                s.run(None, {inp.name: x})
            t = []
            for _ in range(50):
                t0 = time.perf_counter()
                s.run(None, {inp.name: x})
                t.append(time.perf_counter() - t0)
            t = np.array(t) * 1e3
            print(f"latency, {threads} intra-op thread(s), 50 calls: mean {t.mean():.2f} ms, "
                  f"median {np.median(t):.2f} ms, min {t.min():.2f} ms")
    print("VERIFY OK" if ok else "VERIFY FAILED")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
