"""Trains autocbct's depth (height-map) 2D keypoint network for a lying patient, exports it to ONNX
and verifies the export with ONNX Runtime.

Data: `autocbct dev depth-crops --seeds 200 --per-seed 5 --out depth_crops.npz` (seeds 100-299,
15000 crops): `height_m` [N,128,128] (height above the patient surface in metres, clamped to
[-0.1, 0.6], -0.1 = no return), `uv` [N,15,2] (x, y fractions of the crop side), `in_frustum`,
`occluded` [N,15], `scenario` [N] (lab-head, lab-radial, draped, cluttered, staff-walkthrough).
Samples come in consecutive groups per (scenario, seed); the split takes the last 12% of each
scenario's samples (rounded up to whole 15-crop groups, after a 15-crop gap) as validation, so
validation patients are unseen.

Model: a compact encoder-decoder (strided 3x3 conv + batch norm + ReLU down to 1/16, upsampling
with skip connections back to 1/2 = 64x64 heatmaps, 15 channels). The first model had 32x32
heatmaps: a cell of 4 input pixels, against a PCK@0.1 threshold of about 2. Loss: MSE against
Gaussian heatmaps (sigma 2 cells), joints outside the crop masked out. Adam + cosine schedule,
fixed seeds. Augmentation: horizontal flip with left/right joint swap, rotation (+-10 deg), scale
(+-10%), translation, pixel dropout / rectangular holes to -0.1, 3 mm Gaussian height noise.

Export: input `height` float32 NHWC [1,128,128,1] (transposed inside the graph), output `keypoints`
float32 [1,1,15,3] = (y, x, score), y and x normalized to [0,1] of the input (pixel centres at
(i+0.5)/128). Decoding inside the graph, argmax-free: a 9x9 window around the heatmap peak
(peak mask dilated by max pooling) and, inside it, the centroid of the heatmap above 30% of the
peak (a level set of a Gaussian is symmetric about its centre, so this is sub-cell accurate);
score = the peak value clamped to [0,1].

Usage: python train.py depth_crops.npz out_dir [--epochs E] [--batch B] [--lr LR]

The second stage's depth zoom network (`assets/models/depth_zoom/`) is the same network,
fine-tuned from this one's weights on the upper-body zoom crops:
`autocbct dev depth-crops --zoom --seeds 200 --per-seed 4 --out zoom_crops.npz`, then
`python train.py zoom_crops.npz out_dir --init depth_keypoints/net.pt --group 12 --lr 1e-3
--epochs 10 --time-limit 1500 --stem depth_zoom --name depth-zoom-heightmap`.

The part network (`assets/models/depth_parts/`) is fine-tuned from the shipped depth zoom's ONNX
file (its batch norms are folded into the convolutions, so they stay frozen) on the second
stage's forearm and head crops: `autocbct dev depth-crops --parts --seeds 150 --per-seed 2 --out
part_crops.npz`, then `python train.py part_crops.npz out_dir --init-onnx
../depth_zoom/depth_zoom.onnx --group 18 --lr 1e-3 --epochs 8 --time-limit 1200 --stem
depth_parts --name depth-parts-heightmap --source "..."`.
"""

import argparse
import hashlib
import json
import math
import os
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

SEED = 7
torch.manual_seed(SEED)
np.random.seed(SEED)
torch.set_num_threads(2)

JOINTS = ["right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
          "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow",
          "left_wrist", "neck", "head_top", "nose"]
FLIP_PERM = [5, 4, 3, 2, 1, 0, 11, 10, 9, 8, 7, 6, 12, 13, 14]
SCENARIOS = ["lab-head", "lab-radial", "draped", "cluttered", "staff-walkthrough"]
R_SHO, R_HIP, L_SHO, L_HIP = 8, 2, 9, 3
S = 128  # input side
H = 64  # heatmap side
SIGMA = 2.0  # heatmap cells
WIN = 9  # decode window, cells
FLOOR = -0.1
CEIL = 0.6


# ----------------------------------------------------------------------------------------- data

def load(path):
    d = np.load(path)
    h = d["height_m"].astype(np.float32)
    uv = d["uv"].astype(np.float32)
    scen = d["scenario"].astype(np.int64)
    inf = d["in_frustum"].astype(np.float32)
    occ = d["occluded"].astype(np.float32)
    return h, uv, scen, inf, occ


def split(scen, frac=0.12, group=15):
    """Per scenario: the last `frac` of its samples (whole groups) -> validation, a one-group gap
    before them is dropped, the rest -> training."""
    tr, va = [], []
    for s in np.unique(scen):
        idx = np.nonzero(scen == s)[0]
        n = len(idx)
        nv = int(math.ceil(frac * n / group)) * group
        nv = min(nv, max(n // 4, 1))
        gap = group if n - nv - group > n // 2 else 0
        va.append(idx[n - nv:])
        tr.append(idx[: n - nv - gap])
    return np.concatenate(tr), np.concatenate(va)


def augment(h, uv, gen):
    """h [B,1,S,S] heights, uv [B,15,2] (x, y fractions). Returns augmented copies."""
    b = h.shape[0]
    dev = h.device
    # horizontal flip with left/right swap
    flip = torch.rand(b, generator=gen) < 0.5
    if flip.any():
        h = h.clone()
        uv = uv.clone()
        h[flip] = torch.flip(h[flip], dims=[3])
        f = uv[flip][:, FLIP_PERM]
        f[..., 0] = 1.0 - f[..., 0]
        uv[flip] = f
    # similarity transform: output normalized coords p_out -> input p_in = A p_out + t
    ang = (torch.rand(b, generator=gen) * 2 - 1) * math.radians(10.0)
    sc = 1.0 + (torch.rand(b, generator=gen) * 2 - 1) * 0.10  # zoom factor
    tx = (torch.rand(b, generator=gen) * 2 - 1) * 0.08  # in normalized [-1,1] units (= 4% of side)
    ty = (torch.rand(b, generator=gen) * 2 - 1) * 0.08
    cos, sin = torch.cos(ang) / sc, torch.sin(ang) / sc
    A = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)  # [B,2,2]
    t = torch.stack([tx, ty], -1)
    theta = torch.cat([A, t[:, :, None]], -1)
    grid = F.affine_grid(theta, list(h.shape), align_corners=False)
    h = F.grid_sample(h - FLOOR, grid, mode="bilinear", padding_mode="zeros",
                      align_corners=False) + FLOOR
    p = uv * 2 - 1
    p = torch.einsum("bij,bkj->bki", torch.linalg.inv(A), p - t[:, None, :])
    uv = (p + 1) / 2
    # height noise (~3 mm) on valid pixels, then holes
    valid = h > FLOOR + 1e-4
    h = torch.where(valid, h + torch.randn(h.shape, generator=gen) * 0.003, h)
    # random pixel dropout: per-sample rate in [0, 5%]
    rate = torch.rand(b, 1, 1, 1, generator=gen) * 0.05 * (torch.rand(b, 1, 1, 1, generator=gen) < 0.6)
    drop = torch.rand(h.shape, generator=gen) < rate
    h = torch.where(drop, torch.full_like(h, FLOOR), h)
    # a few rectangular holes (missing returns) in some samples
    for i in range(b):
        if torch.rand(1, generator=gen).item() < 0.3:
            for _ in range(int(torch.randint(1, 4, (1,), generator=gen))):
                hh, ww = (int(v) for v in torch.randint(3, 14, (2,), generator=gen))
                y0, x0 = (int(v) for v in torch.randint(0, S - 14, (2,), generator=gen))
                h[i, :, y0:y0 + hh, x0:x0 + ww] = FLOOR
    h = h.clamp(FLOOR, CEIL)
    return h.to(dev), uv


def heat_targets(uv):
    """Gaussian heatmaps [B,15,H,H] and the mask [B,15] of joints inside the crop."""
    c = (torch.arange(H, dtype=torch.float32) + 0.5)
    gx = uv[..., 0:1] * H  # [B,15,1]
    gy = uv[..., 1:2] * H
    ex = torch.exp(-((c[None, None, :] - gx) ** 2) / (2 * SIGMA ** 2))  # [B,15,H]
    ey = torch.exp(-((c[None, None, :] - gy) ** 2) / (2 * SIGMA ** 2))
    tgt = ey[..., :, None] * ex[..., None, :]
    inside = ((uv >= 0) & (uv <= 1)).all(-1).float()
    return tgt, inside


# ---------------------------------------------------------------------------------------- model

def cbr(cin, cout, stride=1, dil=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dil, dilation=dil, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Res(nn.Module):
    def __init__(self, c, dil=1):
        super().__init__()
        self.a = cbr(c, c, dil=dil)
        self.b = nn.Sequential(nn.Conv2d(c, c, 3, 1, padding=dil, dilation=dil, bias=False),
                               nn.BatchNorm2d(c))

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class Net(nn.Module):
    """Heights [B,1,128,128] (metres) -> heatmaps [B,15,64,64]."""

    def __init__(self, c=(16, 32, 80, 144)):
        super().__init__()
        c1, c2, c3, c4 = c
        self.stem = nn.Sequential(cbr(1, c1, 2), cbr(c1, c1))  # 64
        self.d2 = nn.Sequential(cbr(c1, c2, 2), Res(c2))  # 32
        self.d3 = nn.Sequential(cbr(c2, c3, 2), Res(c3))  # 16
        self.d4 = nn.Sequential(cbr(c3, c4, 2), Res(c4), Res(c4, dil=2))  # 8
        self.l4 = nn.Sequential(nn.Conv2d(c4, c3, 1, bias=False), nn.BatchNorm2d(c3))
        self.u3 = Res(c3)
        self.l3 = nn.Sequential(nn.Conv2d(c3, c2, 1, bias=False), nn.BatchNorm2d(c2))
        self.u2 = nn.Sequential(cbr(c2, c2), cbr(c2, c2))
        self.l2 = nn.Sequential(nn.Conv2d(c2, c1, 1, bias=False), nn.BatchNorm2d(c1))
        self.u1 = nn.Sequential(cbr(c1, 24), cbr(24, 24))
        self.head = nn.Conv2d(24, 15, 1)
        nn.init.constant_(self.head.bias, 0.0)

    def forward(self, h):
        x = (h - 0.1) * 5.0
        s1 = self.stem(x)
        s2 = self.d2(s1)
        s3 = self.d3(s2)
        s4 = self.d4(s3)
        y = F.relu(F.interpolate(self.l4(s4), scale_factor=2.0, mode="nearest") + s3)
        y = self.u3(y)
        y = F.relu(F.interpolate(self.l3(y), scale_factor=2.0, mode="nearest") + s2)
        y = self.u2(y)
        y = F.relu(F.interpolate(self.l2(y), scale_factor=2.0, mode="nearest") + s1)
        y = self.u1(y)
        return self.head(y)


def decode(hm, win=WIN, frac=0.3):
    """hm [B,15,H,H] -> [B,15,3] (y, x, score); argmax-free, in normalized [0,1] coordinates."""
    b, k, hh, ww = hm.shape
    m = hm.amax(dim=(2, 3), keepdim=True)
    peak = (hm >= m).float()
    window = F.max_pool2d(peak, win, stride=1, padding=win // 2)
    w = window * F.relu(hm - frac * m) + 1e-12 * window
    ws = w.sum(dim=(2, 3))
    cy = (torch.arange(hh, dtype=hm.dtype, device=hm.device) + 0.5) / hh
    cx = (torch.arange(ww, dtype=hm.dtype, device=hm.device) + 0.5) / ww
    y = (w.sum(3) * cy).sum(2) / ws
    x = (w.sum(2) * cx).sum(2) / ws
    score = m[..., 0, 0].clamp(0.0, 1.0)
    return torch.stack([y, x, score], -1)


class Export(nn.Module):
    """NHWC [1,128,128,1] heights -> [1,1,15,3] (y, x, score)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, height):
        hm = self.net(height.permute(0, 3, 1, 2))
        return decode(hm)[:, None]


def init_from_onnx(net, path, sample):
    """Loads the weights of an exported model of this architecture. The export folded each batch
    norm into the convolution before it, so each convolution takes the folded weight, its batch
    norm becomes the identity carrying the folded bias, and the batch norms must stay in
    inference mode while training (--freeze-bn). Checked against ONNX Runtime on `sample`."""
    import onnx
    from onnx import numpy_helper
    mo = onnx.load(path)
    init = {i.name: numpy_helper.to_array(i) for i in mo.graph.initializer}
    convs_onnx = [n for n in mo.graph.node if n.op_type == "Conv"]
    order = []
    hooks = [m.register_forward_hook(lambda m, i, o: order.append(m))
             for m in net.modules() if isinstance(m, nn.Conv2d)]
    net.eval()
    with torch.no_grad():
        net(torch.zeros(1, 1, S, S))
    for hk in hooks:
        hk.remove()
    assert len(order) == len(convs_onnx), (len(order), len(convs_onnx))
    bn_after = {}
    mods = list(net.modules())
    for seq in mods:
        if isinstance(seq, nn.Sequential):
            ch = list(seq.children())
            for a, b in zip(ch, ch[1:]):
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    bn_after[id(a)] = b
    with torch.no_grad():
        for conv, node in zip(order, convs_onnx):
            w = torch.from_numpy(init[node.input[1]].copy())
            assert tuple(w.shape) == tuple(conv.weight.shape), (node.name, w.shape, conv.weight.shape)
            conv.weight.copy_(w)
            b = torch.from_numpy(init[node.input[2]].copy()) if len(node.input) > 2 else None
            bn = bn_after.get(id(conv))
            if bn is not None:
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
                bn.weight.fill_(1.0)
                bn.bias.copy_(b if b is not None else torch.zeros_like(bn.bias))
            else:
                assert conv.bias is not None and b is not None, node.name
                conv.bias.copy_(b)
    import onnxruntime as ort
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    exp = Export(net).eval()
    diff = 0.0
    for x in sample:
        x = x[None, :, :, None].astype(np.float32)
        with torch.no_grad():
            ref = exp(torch.from_numpy(x)).numpy()
        got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
        diff = max(diff, float(np.abs(ref - got).max()))
    print(f"weights from {path}: max |torch - onnx| = {diff:.2e}", flush=True)
    assert diff < 1e-4, diff


# ----------------------------------------------------------------------------------- evaluation

@torch.no_grad()
def predict(net, h, bs=128):
    net.eval()
    out = []
    for i in range(0, len(h), bs):
        x = torch.from_numpy(h[i:i + bs])[:, None]
        out.append(decode(net(x)).numpy())
    return np.concatenate(out)


def metrics(pred, uv, scen, occ):
    """pred [N,15,3] (y, x, score), uv [N,15,2] (x, y). Errors in 128-px crop pixels for joints
    inside the crop; PCK normalized by the torso (mean of the two shoulder-hip distances)."""
    gt = uv[..., ::-1] * S  # (y, x) px
    pp = pred[..., :2] * S
    err = np.linalg.norm(pp - gt, axis=-1)  # [N,15]
    inside = ((uv >= 0) & (uv <= 1)).all(-1)
    torso = 0.5 * (np.linalg.norm(gt[:, R_SHO] - gt[:, R_HIP], axis=-1)
                   + np.linalg.norm(gt[:, L_SHO] - gt[:, L_HIP], axis=-1))
    rel = err / np.maximum(torso[:, None], 1e-6)

    def summary(sel):
        msk = inside & sel[:, None]
        r = {"n_crops": int(sel.sum()), "n_joints": int(msk.sum())}
        if msk.sum() == 0:
            return r
        r["mean_px"] = float(err[msk].mean())
        r["median_px"] = float(np.median(err[msk]))
        r["pck@0.1"] = float((rel[msk] < 0.1).mean())
        r["pck@0.15"] = float((rel[msk] < 0.15).mean())
        r["pck@0.2"] = float((rel[msk] < 0.2).mean())
        r["mean_torso_px"] = float(torso[sel].mean())
        vis = msk & (occ < 0.5)
        hid = msk & (occ >= 0.5)
        if vis.any():
            r["visible_mean_px"] = float(err[vis].mean())
        if hid.any():
            r["occluded_mean_px"] = float(err[hid].mean())
        r["mean_score_inside"] = float(pred[..., 2][msk].mean())
        out = ~inside & sel[:, None]
        if out.any():
            r["mean_score_outside"] = float(pred[..., 2][out].mean())
        pj = {}
        for j, name in enumerate(JOINTS):
            mj = msk[:, j]
            if mj.any():
                pj[name] = {"mean_px": float(err[mj, j].mean()),
                            "pck@0.1": float((rel[mj, j] < 0.1).mean()),
                            "pck@0.15": float((rel[mj, j] < 0.15).mean())}
        r["per_joint"] = pj
        return r

    res = {"overall": summary(np.ones(len(uv), bool))}
    for s, name in enumerate(SCENARIOS):
        if (scen == s).any():
            res[name] = summary(scen == s)
    return res


def brief(m):
    o = m["overall"]
    return {k: round(o[k], 4) for k in ("mean_px", "pck@0.1", "pck@0.15") if k in o}


# ----------------------------------------------------------------------------------------- main

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("out_dir")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--time-limit", type=float, default=0.0,
                    help="seconds; if >0, the epoch count is cut so training ends in time")
    ap.add_argument("--init", default=None, help="start from these weights (a net.pt)")
    ap.add_argument("--group", type=int, default=15, help="crops per (scenario, seed)")
    ap.add_argument("--stem", default="depth_keypoints", help="file stem of the .onnx/.json")
    ap.add_argument("--name", default="depth-keypoints-heightmap", help="the sidecar's name")
    ap.add_argument("--init-onnx", default=None,
                    help="start from a shipped ONNX model of this architecture (batch norm folded "
                         "into its convolutions); implies --freeze-bn")
    ap.add_argument("--freeze-bn", action="store_true",
                    help="keep batch norm in inference mode while training (fine-tuning)")
    ap.add_argument("--source", default=None, help="the sidecar's provenance.source")
    args = ap.parse_args()
    os.makedirs(args.out_dir, exist_ok=True)
    t0 = time.time()

    h, uv, scen, inf, occ = load(args.data)
    tr, va = split(scen, group=args.group)
    print(f"{len(h)} crops: train {len(tr)}, val {len(va)}", flush=True)
    htr, uvtr = torch.from_numpy(h[tr]), torch.from_numpy(uv[tr])

    net = Net()
    if args.init:
        net.load_state_dict(torch.load(args.init))
        print(f"weights from {args.init}", flush=True)
    if args.init_onnx:
        init_from_onnx(net, args.init_onnx, h[va[:4]])
        args.freeze_bn = True
    nparam = sum(p.numel() for p in net.parameters())
    print(f"parameters: {nparam}", flush=True)
    net = net.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr, weight_decay=1e-5)
    steps_per_epoch = len(tr) // args.batch
    # LR: linear warm-up over the first epoch, then cosine to 1% over the remaining epochs. With
    # --time-limit, the epoch count can only shrink (from epoch 2 on, from the last epochs'
    # duration) so that training ends, annealed, in time; the final count is logged.
    plan = {"epochs": args.epochs}

    def lr_at(step):
        if step < steps_per_epoch:
            return 0.05 + 0.95 * step / steps_per_epoch
        rest = max((plan["epochs"] - 1) * steps_per_epoch, 1)
        t = min((step - steps_per_epoch) / rest, 1.0)
        return 0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * t))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    gen = torch.Generator().manual_seed(SEED)
    log = {"args": vars(args), "n_train": int(len(tr)), "n_val": int(len(va)),
           "parameters": int(nparam), "epochs": []}
    ep = 0
    times = []
    while ep < plan["epochs"]:
        te = time.time()
        net.train()
        if args.freeze_bn:
            for m in net.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.eval()
        perm = torch.randperm(len(tr), generator=gen)
        tot, n = 0.0, 0
        for it in range(steps_per_epoch):
            bi = perm[it * args.batch:(it + 1) * args.batch]
            x, u = augment(htr[bi][:, None], uvtr[bi], gen)
            x = x.contiguous(memory_format=torch.channels_last)
            tgt, inside = heat_targets(u)
            pred = net(x)
            loss = (((pred - tgt) ** 2).mean((2, 3)) * inside).sum() / inside.sum().clamp(min=1) * 1000
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            tot += loss.item()
            n += 1
        pv = predict(net, h[va])
        m = metrics(pv, uv[va], scen[va], occ[va])
        rec = {"epoch": ep + 1, "train_loss": tot / max(n, 1), "lr": sched.get_last_lr()[0],
               "val": brief(m), "val_draped": {k: round(m["draped"][k], 4)
                                               for k in ("mean_px", "pck@0.1", "pck@0.15")}
               if "draped" in m and "mean_px" in m["draped"] else None,
               "epoch_s": round(time.time() - te, 1)}
        log["epochs"].append(rec)
        print(json.dumps(rec), flush=True)
        torch.save(net.state_dict(), os.path.join(args.out_dir, "net.pt"))
        dt = time.time() - te
        times.append(dt)
        ep += 1
        if args.time_limit > 0 and ep >= 2 and ep < plan["epochs"]:
            # shrink the plan (never grow it) if the remaining epochs would overrun the limit
            per = max(float(np.mean(times[1:][-2:])), 1e-3) * 1.05
            left = args.time_limit - (time.time() - t0)
            fit = ep + max(int(left / per), 1)
            if fit < plan["epochs"]:
                print(f"epoch time {per:.0f} s: plan {plan['epochs']} -> {fit} epochs", flush=True)
                plan["epochs"] = fit
                log["epochs_planned"] = fit
    train_s = time.time() - t0

    # final validation
    pv = predict(net, h[va])
    log["final_validation"] = metrics(pv, uv[va], scen[va], occ[va])
    log["train_wall_s"] = round(train_s, 1)

    # export
    net.eval()
    exp = Export(net).eval()
    onnx_path = os.path.join(args.out_dir, args.stem + ".onnx")
    dummy = torch.from_numpy(h[va[:1]])[..., None]
    # The batch dimension is dynamic: the program runs a view's shifted and part crops in one call.
    torch.onnx.export(exp, (dummy,), onnx_path, input_names=["height"], output_names=["keypoints"],
                      dynamic_axes={"height": {0: "N"}, "keypoints": {0: "N"}},
                      opset_version=17, dynamo=False)
    import onnx
    mo = onnx.load(onnx_path)
    onnx.checker.check_model(mo)

    # verification with ONNX Runtime
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    ins, outs = sess.get_inputs(), sess.get_outputs()
    assert [i.name for i in ins] == ["height"] and list(ins[0].shape) == ["N", S, S, 1]
    assert [o.name for o in outs] == ["keypoints"] and list(outs[0].shape) == ["N", 1, 15, 3]
    maxdiff = 0.0
    rng = np.random.default_rng(SEED)
    for i in rng.choice(va, size=8, replace=False):
        x = h[i][None, :, :, None].astype(np.float32)
        with torch.no_grad():
            ref = exp(torch.from_numpy(x)).numpy()
        got = sess.run(["keypoints"], {"height": x})[0]
        maxdiff = max(maxdiff, float(np.abs(ref - got).max()))
    x = h[va[0]][None, :, :, None].astype(np.float32)
    for _ in range(10):
        sess.run(["keypoints"], {"height": x})
    tl = time.perf_counter()
    for _ in range(100):
        sess.run(["keypoints"], {"height": x})
    lat = (time.perf_counter() - tl) / 100 * 1000
    log["verification"] = {"ort_version": ort.__version__, "max_abs_diff_vs_torch": maxdiff,
                           "ort_latency_ms_1thread_mean100": round(lat, 3)}
    log["wall_s"] = round(time.time() - t0, 1)
    print(json.dumps(log["verification"]), flush=True)
    assert maxdiff < 1e-4, maxdiff

    with open(os.path.join(args.out_dir, "training_log.json"), "w") as f:
        json.dump(log, f, indent=1)

    sha = hashlib.sha256(open(onnx_path, "rb").read()).hexdigest()
    fv = log["final_validation"]
    zoom = args.init is not None or args.init_onnx is not None
    side = {
        "name": args.name,
        "branch": "depth",
        "file": args.stem + ".onnx",
        "sha256": sha,
        "input": {"name": "height", "shape": [1, 128, 128, 1], "dtype": "float32",
                  "layout": "NHWC", "channels": "height_m", "range": [-0.1, 0.6]},
        "output": {"name": "keypoints", "shape": [1, 1, 15, 3], "dtype": "float32",
                   "layout": "keypoint_yx_score", "coordinates": "normalized",
                   "heatmap_side": H},
        "joints": JOINTS,
        "provenance": {"source": args.source or (
                           "trained by the autocbct authors on simulated height-map crops: "
                           + ("autocbct dev depth-crops --zoom --seeds 200 --per-seed 4, "
                              "fine-tuned from depth_keypoints" if zoom else
                              "autocbct dev depth-crops --seeds 200 --per-seed 5")),
                       "recipe": "../depth_keypoints/train.py" if zoom else "train.py"},
        "licence": "Apache-2.0 (trained by the autocbct authors on synthetic data from the simulated suite)",
        "architecture": {"type": "encoder-decoder heatmap net (1/16 bottleneck, skips, 64x64 heatmaps)",
                         "parameters": int(nparam),
                         "decode": "argmax-free: 9x9 window around the peak, centroid of heatmap above 30% of peak; score = peak clamped to [0,1]",
                         "opset": 17},
        "training": {"crops_train": int(len(tr)), "crops_val": int(len(va)),
                     "epochs": len(log["epochs"]), "wall_s": log["wall_s"]},
        "validation": {k: {kk: fv[k][kk] for kk in ("mean_px", "pck@0.1", "pck@0.15")}
                       for k in ("overall", "draped") if k in fv and "mean_px" in fv[k]},
        "ort_latency_ms_1thread": round(lat, 3),
    }
    with open(os.path.join(args.out_dir, args.stem + ".json"), "w") as f:
        json.dump(side, f, indent=1)
        f.write("\n")
    print(json.dumps({"sha256": sha, "val": brief(log["final_validation"])}), flush=True)


if __name__ == "__main__":
    main()
