"""Trains autocbct's body regressor: a PointNet-style network from the paper's 15 3D keypoints to
SMPL pose θ (72) and shape β (10), on synthetic pairs from the body model and the lying-pose prior,
then exports it to ONNX.

Data: `autocbct dev smpl-pairs --n 120000 --out pairs.npz` (keypoints centred on the mid-hip
point, with 1 cm of noise). Architecture (as the paper): 3 convolutions (kernel 1) with batch
norm, max pooling over the keypoints, 3 fully connected layers. Each keypoint carries its index
(one-hot), so the network knows which joint is which. Loss: θ and β errors, plus the keypoint error
of the model posed with the prediction (a differentiable skinning of the keypoint vertices).

Usage: python train.py pairs.npz ../../body/anny_smpl.npz out_dir [epochs]
"""

import json
import sys
import time

import numpy as np
import torch
import torch.nn as nn

torch.manual_seed(7)
np.random.seed(7)
torch.set_num_threads(2)

PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
LEFT_HIP, RIGHT_HIP = 3, 2  # indices in the paper's 15


class Skinning(nn.Module):
    """SMPL skinning reduced to the keypoints: keypoint k = sum_j A_j (sum_v R_kv w_vj v_v), and
    v_v is linear in the shape, so the inner sums are precomputed (exact, and small: 15 x 24)."""

    def __init__(self, model_path):
        super().__init__()
        m = np.load(model_path)
        kp = m["kp15_regressor"].astype(np.float64)
        w = m["weights"].astype(np.float64)
        vt = m["v_template"].astype(np.float64)
        sd = m["shapedirs"][:, :, :10].astype(np.float64)
        jreg = m["J_regressor"].astype(np.float64)
        rw = np.einsum("kv,vj->kjv", kp, w)  # (15, 24, V)
        p0 = np.concatenate([np.einsum("kjv,vc->kjc", rw, vt), rw.sum(-1)[..., None]], -1)  # (15, 24, 4)
        pb = np.einsum("kjv,vcb->kjcb", rw, sd)  # (15, 24, 3, 10)
        self.register_buffer("p0", torch.tensor(p0, dtype=torch.float32))
        self.register_buffer("pb", torch.tensor(pb, dtype=torch.float32))
        self.register_buffer("jvt", torch.tensor(jreg @ vt, dtype=torch.float32))
        self.register_buffer("jsd", torch.tensor(np.einsum("jv,vcb->jcb", jreg, sd), dtype=torch.float32))

    @staticmethod
    def rodrigues(r):
        angle = torch.linalg.norm(r, dim=-1, keepdim=True).clamp(min=1e-8)
        axis = r / angle
        x, y, z = axis.unbind(-1)
        zero = torch.zeros_like(x)
        k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*r.shape[:-1], 3, 3)
        eye = torch.eye(3, device=r.device).expand_as(k)
        s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
        return eye + s * k + (1 - c) * (k @ k)

    def forward(self, theta, betas):
        b = theta.shape[0]
        j = self.jvt[None] + torch.einsum("jcb,nb->njc", self.jsd, betas)
        rot = self.rodrigues(theta.reshape(b, 24, 3))
        g = []
        bottom = torch.tensor([0, 0, 0, 1.0]).expand(b, 1, 4)
        for k in range(24):
            p = PARENTS[k]
            t = j[:, k] if p < 0 else j[:, k] - j[:, p]
            local = torch.cat([torch.cat([rot[:, k], t[..., None]], -1), bottom], 1)
            g.append(local if p < 0 else g[p] @ local)
        g = torch.stack(g, 1)
        rest = torch.cat([j, torch.zeros(b, 24, 1)], -1)[..., None]
        a = torch.cat([g[..., :, :3], g[..., :, 3:] - g @ rest], -1)[:, :, :3, :]  # (n, 24, 3, 4)
        q = self.p0[None] + torch.cat([torch.einsum("kjcb,nb->nkjc", self.pb, betas), torch.zeros(b, 15, 24, 1)], -1)
        kp = torch.einsum("njcd,nkjd->nkc", a, q)
        return kp - 0.5 * (kp[:, LEFT_HIP:LEFT_HIP + 1] + kp[:, RIGHT_HIP:RIGHT_HIP + 1])


class Regressor(nn.Module):
    """PointNet-style: per-keypoint convolutions, max pool, fully connected layers."""

    def __init__(self):
        super().__init__()
        self.register_buffer("onehot", torch.eye(15))
        self.conv = nn.Sequential(
            nn.Conv1d(18, 64, 1), nn.BatchNorm1d(64), nn.ReLU(),
            nn.Conv1d(64, 128, 1), nn.BatchNorm1d(128), nn.ReLU(),
            nn.Conv1d(128, 512, 1), nn.BatchNorm1d(512), nn.ReLU(),
        )
        self.fc = nn.Sequential(nn.Linear(512, 512), nn.ReLU(), nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, 82))

    def forward(self, keypoints):
        b = keypoints.shape[0]
        x = torch.cat([keypoints, self.onehot[None].expand(b, 15, 15)], -1).transpose(1, 2)
        f = self.conv(x).amax(dim=2)
        out = self.fc(f)
        return out[:, :72], out[:, 72:]


def main():
    pairs, model_path, out_dir = sys.argv[1], sys.argv[2], sys.argv[3]
    epochs = int(sys.argv[4]) if len(sys.argv) > 4 else 30
    d = np.load(pairs)
    kp = torch.tensor(d["keypoints"], dtype=torch.float32)
    theta = torch.tensor(d["theta"], dtype=torch.float32)
    betas = torch.tensor(d["betas"], dtype=torch.float32)
    n = kp.shape[0]
    n_val = 5000
    skin = Skinning(model_path)
    net = Regressor()
    opt = torch.optim.Adam(net.parameters(), lr=5e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
    train_idx = torch.arange(n_val, n)
    log = []
    t0 = time.time()
    for epoch in range(epochs):
        net.train()
        perm = train_idx[torch.randperm(len(train_idx))]
        total = 0.0
        for i in range(0, len(perm), 512):
            idx = perm[i:i + 512]
            pt, pb = net(kp[idx])
            loss_p = ((pt - theta[idx]) ** 2).mean() + 0.2 * ((pb - betas[idx]) ** 2).mean()
            loss_k = ((skin(pt, pb) - kp[idx]) ** 2).sum(-1).mean()
            loss = loss_p + 200.0 * loss_k
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        net.eval()
        with torch.no_grad():
            pt, pb = net(kp[:n_val])
            err = (skin(pt, pb) - kp[:n_val]).norm(dim=-1).mean().item()
        log.append({"epoch": epoch + 1, "train_loss": total / len(perm), "val_keypoint_error_mm": 1000 * err, "seconds": time.time() - t0})
        print(json.dumps(log[-1]), flush=True)
    net.eval()
    torch.onnx.export(net, (kp[:2],), f"{out_dir}/body_regressor.onnx", input_names=["keypoints"], output_names=["theta", "betas"],
                      dynamic_axes={"keypoints": {0: "n"}, "theta": {0: "n"}, "betas": {0: "n"}}, opset_version=17, dynamo=False)
    with open(f"{out_dir}/training_log.json", "w") as f:
        json.dump({"pairs": n, "validation": n_val, "epochs": epochs, "batch": 512, "optimizer": "Adam, lr 5e-4, cosine", "log": log}, f, indent=1)


if __name__ == "__main__":
    main()
