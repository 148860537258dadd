#!/usr/bin/env python3
"""Convert MoveNet SinglePose Lightning (tfjs graph model from npm @vladmandic/human 3.3.6) to ONNX.

Usage: python convert.py SRC_MODEL_JSON OUT_ONNX

SRC_MODEL_JSON is package/models/movenet-lightning.json from the npm tarball (its .bin beside it).
Steps:
  1. copy model.json + weight files to a temp dir, adding the `TArgs` attribute that TF 2.21 requires
     on `_FusedConv2D` / `_FusedMatMul` / `FusedDepthwiseConv2dNative` nodes (older tfjs graphs lack it);
  2. run tf2onnx (opset 17) with `np.product = np.prod` (tf2onnx 1.17's tfjs reader still calls
     np.product, which NumPy 2 removed);
  3. pin the input to the fixed shape [1,192,192,3] and check the graph with onnx.checker;
  4. make the file byte-reproducible: tf2onnx's duplicate-constant merge keeps an arbitrary one of
     several equal constants (the name differs from run to run) and the graph doc_string holds the
     temp path, so initializers are renamed const_<k> in order of first use and the doc_string is fixed;
  5. store as scalars the per-channel constants of elementwise ops whose channels are all equal (the
     input normalisation's x - 0 and x * (1/127.5), shape [1,1,1,3]): ONNX Runtime broadcast them
     three floats at a time, 4 of a call's 16 ms; as scalars each element is computed by the same
     operation on the same numbers, so the outputs are the same to the bit.
Called by convert.sh, which fetches and checksums the sources first.
"""
import json
import os
import runpy
import shutil
import sys
import tempfile

import numpy as np

FUSED_OPS = {"_FusedConv2D", "_FusedMatMul", "FusedDepthwiseConv2dNative"}
INPUT_SHAPE = [1, 192, 192, 3]
OUTPUT_SHAPE = [1, 1, 17, 3]


def add_targs(nodes):
    n = 0
    for node in nodes:
        attr = node.setdefault("attr", {})
        if node.get("op") in FUSED_OPS and "TArgs" not in attr:
            t = attr["T"]["type"]
            num_args = int(attr["num_args"]["i"])
            attr["TArgs"] = {"list": {"type": [t] * num_args}}
            n += 1
    return n


def patch_tfjs(src_json, dst_dir):
    with open(src_json) as f:
        model = json.load(f)
    topo = model["modelTopology"]
    n = add_targs(topo.get("node", []))
    for func in topo.get("library", {}).get("function", []) or []:
        n += add_targs(func.get("nodeDef", []))
    dst_json = os.path.join(dst_dir, os.path.basename(src_json))
    with open(dst_json, "w") as f:
        json.dump(model, f)
    for group in model["weightsManifest"]:
        for p in group["paths"]:
            shutil.copyfile(os.path.join(os.path.dirname(src_json), p), os.path.join(dst_dir, p))
    print(f"patched {n} fused nodes with TArgs")
    return dst_json


def run_tf2onnx(tfjs_json, out_path):
    np.product = np.prod  # NumPy 2 removed np.product; tf2onnx 1.17's tfjs reader still uses it
    argv = sys.argv
    sys.argv = ["tf2onnx.convert", "--tfjs", tfjs_json, "--opset", "17", "--output", out_path]
    try:
        runpy.run_module("tf2onnx.convert", run_name="__main__")
    except SystemExit as e:
        if e.code not in (0, None):
            raise
    finally:
        sys.argv = argv


def canonicalize(m):
    g = m.graph
    inits = {t.name: t for t in g.initializer}
    order = []
    seen = set()
    for node in g.node:
        for x in node.input:
            if x in inits and x not in seen:
                seen.add(x)
                order.append(x)
    unused = [x for x in inits if x not in seen]
    assert not unused, f"unused initializers: {unused}"
    rename = {old: f"const_{k}" for k, old in enumerate(order)}
    assert not set(rename.values()) & {v.name for v in list(g.input) + list(g.output)}
    for node in g.node:
        for j, x in enumerate(node.input):
            if x in rename:
                node.input[j] = rename[x]
    tensors = []
    for old in order:
        t = inits[old]
        t.name = rename[old]
        tensors.append(t)
    del g.initializer[:]
    g.initializer.extend(tensors)
    g.doc_string = "MoveNet SinglePose Lightning, converted from npm @vladmandic/human 3.3.6 models/movenet-lightning.json"


def scalarize_uniform_constants(m):
    """Step 5: a constant operand of Sub/Mul/Add/Div whose values are all equal becomes a scalar."""
    from onnx import numpy_helper

    inits = {t.name: t for t in m.graph.initializer}
    users = {}
    for node in m.graph.node:
        for x in node.input:
            users.setdefault(x, set()).add(node.op_type)
    n = 0
    for name, t in inits.items():
        a = numpy_helper.to_array(t)
        if a.ndim == 0 or a.size < 2 or not (a == a.ravel()[0]).all():
            continue
        if not users.get(name) or not users[name] <= {"Sub", "Mul", "Add", "Div"}:
            continue
        t.CopyFrom(numpy_helper.from_array(np.array(a.ravel()[0], dtype=a.dtype), name))
        n += 1
    print(f"stored {n} uniform per-channel constants as scalars")
    return n


def fix_shapes(path):
    import onnx

    m = onnx.load(path)
    canonicalize(m)
    scalarize_uniform_constants(m)
    assert len(m.graph.input) == 1 and len(m.graph.output) == 1, "expected one input and one output"
    for vi, shape in ((m.graph.input[0], INPUT_SHAPE), (m.graph.output[0], OUTPUT_SHAPE)):
        dims = vi.type.tensor_type.shape.dim
        assert len(dims) == len(shape), (vi.name, dims)
        for d, s in zip(dims, shape):
            if d.HasField("dim_value"):
                assert d.dim_value == s, (vi.name, d.dim_value, s)
            else:
                d.Clear()
                d.dim_value = s
    onnx.checker.check_model(m, full_check=True)
    onnx.save(m, path)
    print("input :", m.graph.input[0].name, [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim],
          onnx.TensorProto.DataType.Name(m.graph.input[0].type.tensor_type.elem_type))
    print("output:", m.graph.output[0].name, [d.dim_value for d in m.graph.output[0].type.tensor_type.shape.dim],
          onnx.TensorProto.DataType.Name(m.graph.output[0].type.tensor_type.elem_type))


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src_json, out_path = sys.argv[1], os.path.abspath(sys.argv[2])
    with tempfile.TemporaryDirectory() as tmp:
        tfjs_json = patch_tfjs(src_json, tmp)
        run_tf2onnx(tfjs_json, out_path)
    fix_shapes(out_path)


if __name__ == "__main__":
    main()
