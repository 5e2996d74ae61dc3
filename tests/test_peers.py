"""The PyTorch peers of the benchmark suite (`benchmarks/peers.py`) solve the same
problem as udeslung: the hand-written PyTorch right-hand side equals udeslung's vector
field to rounding, torchdiffeq's and torchode's trajectories equal udeslung's to the
solvers' tolerance, and the gradients of the same loss agree. Needs the extra `peers`
(in the extra `test`)."""

import json
import os

import jax
import numpy as np
import pytest

import udeslung as u
from benchmarks import peers, problems
from benchmarks.report import markdown

torch = pytest.importorskip("torch", reason="the extra `peers` (PyTorch) is not installed")


@pytest.fixture(scope="module")
def paper():
    return problems.paper_problem(horizon=0.3, direct_iterations=5)


def test_torch_rhs_equals_the_vector_field(paper):
    model = peers.torch_model(paper)
    npm = problems.NumpyPaperModel(paper.system)
    states, flat = peers.batch_states(paper, 3)
    for t in (0.0, 0.137, 0.3):
        member = lambda k: jax.tree_util.tree_map(lambda x: x[k], states)
        ref = np.stack([npm.flatten_state(u.vector_field(t, member(k), paper.system)) for k in range(3)])
        got = model(torch.tensor(t, dtype=torch.float64), torch.tensor(flat)).detach().numpy()
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))
        # per-member times (torchode's call) give the same
        per = model(torch.full((3,), t, dtype=torch.float64), torch.tensor(flat)).detach().numpy()
        np.testing.assert_array_equal(per, got)


def test_peer_trajectories_and_gradients_agree_with_udeslung(paper):
    torch_, torchdiffeq, torchode = peers.torch_peers()
    model = peers.torch_model(paper)
    solvers = peers.torch_solvers(torch_, torchdiffeq, torchode, model, paper.ts)
    states, flat = peers.batch_states(paper, 2)
    ref = np.array(paper.problem.target.load.pos)
    ours = peers.udeslung_tasks(paper, states, ref)
    y0 = torch.tensor(flat)
    load = lambda ys: ys[..., -13:-10].detach().numpy()
    pos_tsit5 = np.asarray(ours["forward_tsit5"]()[0])
    for name in ("torchdiffeq dopri5", "torchode tsit5"):  # adaptive, rtol 1e-6: to about 1e-6 m here
        np.testing.assert_allclose(load(solvers[name](y0)), pos_tsit5, atol=2e-5, err_msg=name)
    # RK4 at the same step, torchdiffeq's the 3/8 rule and udeslung's the classical one:
    # their fourth-order errors differ, by 3e-7 m over 0.3 s here
    np.testing.assert_allclose(load(solvers["torchdiffeq rk4"](y0)), np.asarray(ours["forward_rk4"]()[0]),
                               atol=1e-6)
    loss, grad = ours["gradient_rk4"]()
    model.zero_grad()
    tl = peers._load_loss_torch(torch, solvers["torchdiffeq rk4"](y0), torch.tensor(ref))
    tl.backward()
    assert tl.item() == pytest.approx(float(loss), rel=2e-6)  # 4.5e-7 apart: the two RK4 schemes
    # the network's parameters in the same order: layer by layer, weight then bias
    ours_flat = np.concatenate([np.ravel(np.asarray(x)) for lay in grad.mlp.layers
                                for x in (lay.weight, lay.bias)])
    theirs = np.concatenate([np.ravel(p.grad.numpy())
                             for W, b in zip(model.weights, model.biases, strict=True) for p in (W, b)])
    assert np.max(np.abs(theirs - ours_flat)) < 2e-5 * np.max(np.abs(ours_flat))  # 3e-6 here


def test_the_peers_section_runs_through_the_gpu_script_on_the_cpu_and_reports(tmp_path):
    # the GPU script at its tiny size, here on the CPU: the section, its JSON and its page
    from benchmarks import gpu_peers

    out = tmp_path / "gpu.json"
    assert gpu_peers.main(["--quiet", "--tiny", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["command"] == f"python -m benchmarks.gpu_peers --tiny --out {out}"
    pe = res["peers"]
    assert pe["available"] and pe["cpus"] >= 1 and pe["torch_threads"] == 1
    assert pe["jax_backend"] == "cpu" == res["machine"]["backend"] and pe["torch_device"] == "cpu"
    fl = pe["floor"]
    assert fl["rhs_flops"] > 100 and fl["rhs_bytes"] > 100 and fl["dense_gflops"] > 0
    tasks = {r["task"] for r in pe["rows"]}
    assert tasks == {"forward_tsit5_b2", "forward_rk4_b2", "gradient_tsit5_b2", "gradient_rk4_b2"}, tasks
    assert all(r["peer_s"] > 0 and r["udeslung_s"] > 0 and r["ratio"] == r["peer_s"] / r["udeslung_s"]
               for r in pe["rows"])
    page = markdown(res, res["command"], notes="")
    assert "## 7. Against the PyTorch peers" in page
    assert "| `gradient_rk4_b2` | 2 | torchdiffeq rk4 adjoint |" in page
    assert gpu_peers.main(["--out", str(tmp_path / "x.txt")]) == 2


def test_the_peers_cold_start_process_builds_the_same_model_from_its_arrays(paper, tmp_path):
    from benchmarks._torch_model import ModelArrays, model_arrays, torch_model_class

    arrays = model_arrays(problems.NumpyPaperModel(paper.system))
    np.savez(tmp_path / "m.npz", **arrays)
    again = torch_model_class(torch)(ModelArrays(np.load(tmp_path / "m.npz")))
    _, flat = peers.batch_states(paper, 2)
    t, y = torch.tensor(0.21, dtype=torch.float64), torch.tensor(flat)
    want = peers.torch_model(paper)(t, y).detach().numpy()
    np.testing.assert_array_equal(again(t, y).detach().numpy(), want)
    # the fresh process of the cold start: PyTorch alone, to its first gradient
    _, flat1 = peers.batch_states(paper, 1)
    arrays.update(y0=flat1[0], t_eval=np.array(paper.ts), ref=np.array(paper.problem.target.load.pos))
    np.savez(tmp_path / "cold.npz", **arrays)
    code = peers._TORCH_FIRST_GRADIENT.format(path=str(tmp_path / "cold.npz"), method="rk4", dt=0.01,
                                              rtol=1e-6, atol=1e-8)
    assert 0.0 < peers._wall(code, {**os.environ}) < 120.0
    compile(peers._UDESLUNG_FIRST_GRADIENT.format(method="tsit5", dt=0.01, rtol=1e-6, atol=1e-8), "u", "exec")
