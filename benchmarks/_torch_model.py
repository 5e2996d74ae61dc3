"""The paper's UDE right-hand side in PyTorch (`torch_model_class`), and the arrays it is
built from (`model_arrays`, `ModelArrays`), without JAX: a fresh process that imports
only PyTorch can build it (the cold start of `benchmarks.peers`)."""

import numpy as np

ARRAYS = ("m", "J", "JL", "Jinv", "JLinv", "rho", "cd", "mean", "scale", "ts")
SCALARS = ("n", "mL", "grav", "cL", "fs", "quat_gain")


def model_arrays(ref) -> dict:
    """The arrays of a `problems.NumpyPaperModel` `ref` as one flat dict of NumPy arrays
    (for `np.savez`): `ARRAYS`, `SCALARS`, `coeffs` (4, T-1, n, 4) and the layers
    `W0`, `b0`, `W1`, …"""
    out = {k: np.asarray(getattr(ref, k), dtype=np.float64) for k in ARRAYS + SCALARS}
    out["coeffs"] = np.stack([np.asarray(c, dtype=np.float64) for c in ref.coeffs])
    for k, (W, b) in enumerate(ref.layers):
        out[f"W{k}"], out[f"b{k}"] = np.asarray(W, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return out


class ModelArrays:
    """A `NumpyPaperModel`'s attributes back from `model_arrays` (a dict or an `.npz`)."""

    def __init__(self, arrays):
        for k in ARRAYS:
            setattr(self, k, np.asarray(arrays[k]))
        self.n = int(arrays["n"])
        for k in SCALARS[1:]:
            setattr(self, k, float(arrays[k]))
        self.coeffs = list(np.asarray(arrays["coeffs"]))
        count = sum(1 for k in arrays if str(k).startswith("W"))
        self.layers = [(np.asarray(arrays[f"W{k}"]), np.asarray(arrays[f"b{k}"])) for k in range(count)]


def torch_model_class(torch):
    """The class `TorchPaperModel` on the module `torch` (imported by the caller)."""

    class TorchPaperModel(torch.nn.Module):
        """`NumpyPaperModel`'s right-hand side in PyTorch, float64, batched: `forward(t, y)`
        with `y` (B, 13 (n + 1)) in `NumpyPaperModel`'s layout and `t` a scalar or (B,)
        tensor (s); the network's weights and biases are the module's parameters. `ref`:
        a `NumpyPaperModel`, or `ModelArrays` of one."""

        def __init__(self, ref):
            super().__init__()
            T = lambda x: torch.tensor(np.array(x, dtype=np.float64))
            self.n = ref.n
            for name in ("m", "J", "JL", "Jinv", "JLinv", "rho", "cd", "mean", "scale", "ts"):
                self.register_buffer(name, T(getattr(ref, name)))
            self.mL, self.grav, self.cL = ref.mL, ref.grav, float(ref.cL)
            self.fs, self.quat_gain = ref.fs, ref.quat_gain
            self.register_buffer("coeffs", torch.stack([T(c) for c in ref.coeffs]))  # (4, T-1, n, 4): d c b a
            self.weights = torch.nn.ParameterList([torch.nn.Parameter(T(W)) for W, _ in ref.layers])
            self.biases = torch.nn.ParameterList([torch.nn.Parameter(T(b)) for _, b in ref.layers])

        @staticmethod
        def rot(q):
            q = q / torch.linalg.norm(q, dim=-1, keepdim=True)
            w, x, y, z = q.unbind(-1)
            rows = [torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                    torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                    torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)]
            return torch.stack(rows, -2)

        def qdot(self, q, w):
            qw, qv = q[..., :1], q[..., 1:]
            dw = -torch.sum(qv * w, -1, keepdim=True)
            dv = qw * w + torch.linalg.cross(qv, w)
            norm = 1 - torch.sum(q * q, -1, keepdim=True)
            return 0.5 * torch.cat([dw, dv], -1) + self.quat_gain * norm * q

        def inputs(self, t, B):
            t = torch.as_tensor(t, dtype=torch.float64, device=self.ts.device).reshape(-1).expand(B)
            t = torch.clamp(t, self.ts[0], self.ts[-1])
            idx = torch.clamp(torch.searchsorted(self.ts, t, side="left") - 1, 0, self.ts.shape[0] - 2)
            fr = (t - self.ts[idx])[:, None, None]
            d, c, b, a = self.coeffs[:, idx]  # each (B, n, 4)
            v = a + fr * (b + fr * (c + fr * d))
            return v[..., 0], v[..., 1:]

        def forward(self, t, y):
            B, n = y.shape[0], self.n
            sizes = [3 * n, 3 * n, 4 * n, 3 * n, 3, 3, 4, 3]
            x, v, q, w, xl, vl, ql, wl = torch.split(y, sizes, dim=-1)
            x, v, q, w = x.reshape(B, n, 3), v.reshape(B, n, 3), q.reshape(B, n, 4), w.reshape(B, n, 3)
            e3 = torch.tensor([0.0, 0.0, 1.0], dtype=y.dtype, device=y.device)
            thrust, moment = self.inputs(t, B)
            R, RL = self.rot(q), self.rot(ql)  # (B, n, 3, 3), (B, 3, 3): body → world
            weight = (self.m * self.grav)[:, None] * e3
            f_ext = thrust[..., None] * R[..., :, 2] - weight - self.cd[:, None] * v
            fL_ext = -self.mL * self.grav * e3 - self.cL * vl
            rho_w = torch.einsum("bij,nj->bni", RL, self.rho)
            wl_w = torch.einsum("bij,bj->bi", RL, wl)
            p = xl[:, None] + rho_w
            pdot = vl[:, None] + torch.linalg.cross(wl_w[:, None].expand_as(rho_w), rho_w)
            aL0 = fL_ext / self.mL
            alL0 = torch.einsum("ij,bj->bi", self.JLinv, -torch.linalg.cross(wl, wl @ self.JL.T))
            rho = self.rho.expand(B, n, 3)
            body = (torch.linalg.cross(alL0[:, None].expand_as(rho), rho)
                    + torch.linalg.cross(wl[:, None].expand_as(rho),
                                         torch.linalg.cross(wl[:, None].expand_as(rho), rho)))
            pdd0 = aL0[:, None] + torch.einsum("bij,bnj->bni", RL, body)
            to_load = lambda a: torch.einsum("bni,bij->bnj", a, RL)  # world → load frame
            rel_acc = f_ext / self.m[:, None] - pdd0
            feats = torch.cat([to_load(x - p), to_load(v - pdot), to_load(rel_acc)], -1)
            h = (feats - self.mean) / self.scale
            for k, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                h = h @ W.T + b
                if k < len(self.weights) - 1:
                    h = torch.tanh(h)
            on_drone = torch.einsum("bij,bnj->bni", RL, self.fs * h)
            on_load = -on_drone
            fL = fL_ext + on_load.sum(1)
            mL = torch.linalg.cross(rho, torch.einsum("bni,bij->bnj", on_load, RL)).sum(1)
            acc = (f_ext + on_drone) / self.m[:, None]
            Jw = torch.einsum("nij,bnj->bni", self.J, w)
            alpha = torch.einsum("nij,bnj->bni", self.Jinv, moment - torch.linalg.cross(w, Jw))
            accL = fL / self.mL
            alphaL = torch.einsum("ij,bj->bi", self.JLinv, mL - torch.linalg.cross(wl, wl @ self.JL.T))
            parts = [v, acc, self.qdot(q, w), alpha]
            return torch.cat([*(a.reshape(B, -1) for a in parts), vl, accL, self.qdot(ql, wl), alphaL], -1)

    return TorchPaperModel
