"""The train stage: loss goes down, joint gradients reach the encoder, model.h5 round trip and refusals."""

import json
import pickle
import shutil

import h5py
import numpy as np
import pytest
import torch

from e2eplan.errors import ArtifactError
from e2eplan.primitives.io import read_primitives
from e2eplan.train import data as tdata
from e2eplan.train.checkpoint import load_network
from e2eplan.train.config import Mode
from e2eplan.train.loop import DistContext, Objective, Trainer
from e2eplan.train.stage import build_architecture
from tests.support.pictures import colour, read_png
from tests.support.render_synthetic import train_params


def _sets(tiny_data, params):
    from e2eplan.model.network import PlannerNet

    lib = read_primitives(tiny_data["primitives"])
    torch.manual_seed(0)
    net = PlannerNet(build_architecture(params, lib.k, lib.n_points), lib.primitives)
    ds, worlds = tdata.read_inputs(tiny_data["dataset"], tiny_data["worlds"])
    radius = tdata.region_radius(lib.primitives, 2.0, 2.0, 0.25)
    return net, tdata.load_split(ds, "train", worlds, radius), tdata.load_split(ds, "val", worlds, radius)


def test_a_few_imitation_steps_lower_the_loss(tiny_data):
    p = train_params("train.imitation.lr=0.003")
    net, train, _ = _sets(tiny_data, p)
    ctx = DistContext(0, 1, torch.device("cpu"))
    objective = Objective(Mode.IMITATION, p.train, 0.25, 10.0)
    batch = train.batch(np.arange(len(train)))
    before = float(objective(net, batch).total.detach())
    trainer = Trainer(net, Mode.IMITATION, p.train, objective, ctx)
    for epoch in range(12):
        trainer.train_epoch(train, epoch)
    after = float(objective(net, batch).total.detach())
    assert after < 0.9 * before, (before, after)


def test_joint_gradients_reach_the_encoder(tiny_data, imitation_model):
    from e2eplan.opt.layer import CubeTrajectoryLayer

    net, _ = load_network(imitation_model)  # joint mode starts from the imitation model
    net.train()
    _, train, _ = _sets(tiny_data, train_params())
    batch = train.batch(np.arange(4))
    # the trajectory term alone (no cross-entropy, no safety): its gradient goes through the layer
    p = train_params("train.weights.joint_primitive=0", "train.weights.safety=0")
    objective = Objective(Mode.JOINT, p.train, 0.25, 10.0, CubeTrajectoryLayer(pieces=4, lam=5))
    parts = objective(net, batch)
    assert parts.sums["converged"] >= 3 and parts.sums["objective"] > 0
    parts.total.backward()
    g = net.encoder.depth.conv[0].weight.grad
    assert g is not None and torch.isfinite(g).all() and float(g.abs().sum()) > 0
    assert float(net.primitive_head.mlp[-1].weight.grad.abs().sum()) == 0.0  # only the CE reaches the classifier


def test_model_file_round_trip_gives_identical_outputs(tiny_data, imitation_model):
    net, mf = load_network(imitation_model)
    net2, _ = load_network(imitation_model)
    _, _, val = _sets(tiny_data, train_params())
    b = val.batch(np.arange(len(val)))
    with torch.no_grad():
        out1 = net(b["depth"], b["velocity"], b["acceleration"], b["goal"])
        out2 = net2(b["depth"], b["velocity"], b["acceleration"], b["goal"])
    for a, c in zip(out1, out2):
        assert torch.equal(a, c)
    # weights are exactly what was trained: the file's best-epoch record and its final metrics agree
    assert mf.mode == "imitation" and len(mf.history) == 2 and 0 <= mf.best_epoch < 2
    best = mf.history[mf.best_epoch]["val"]
    assert mf.final["val_seen"]["top1"] == pytest.approx(best["top1"])


def test_pickled_weights_and_wrong_schema_are_refused(tmp_path, tiny_data, imitation_model):
    bad = tmp_path / "pickled.h5"
    shutil.copy(imitation_model, bad)
    with h5py.File(bad, "r+") as f:
        name = next(iter(f["weights"]))
        del f["weights"][name]
        f["weights"][name] = np.void(pickle.dumps({"evil": 1}))
    with pytest.raises(ArtifactError, match="not a plain float or bool dataset"):
        load_network(bad)
    with pytest.raises(ArtifactError, match="wrong schema: expected e2eplan/model, found e2eplan/primitives"):
        load_network(tiny_data["primitives"])


def _cli(capsys, *args):
    """Run the CLI in this process (as the console script would) → (exit code, stdout, stderr)."""
    from e2eplan.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _params_file(tmp_path):
    import yaml

    from e2eplan.config import to_dict

    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(to_dict(train_params())))
    return path


def test_cli_refuses_bad_inputs_with_one_line_and_writes_nothing(tmp_path, capsys, tiny_data, imitation_model):
    from tests.support.render_synthetic import make_primitives

    d = tiny_data
    base = ["--dataset", str(d["dataset"]), "--primitives", str(d["primitives"]), "--worlds", str(d["worlds"]), "-q",
            "--params", str(_params_file(tmp_path))]
    other_k = make_primitives(d["experts"], tmp_path / "primitives-k2.h5", k=2)
    no_val = tmp_path / "no-val.h5"
    shutil.copy(d["dataset"], no_val)
    with h5py.File(no_val, "r+") as f:
        f["split"][...] = 0
    cases = {
        "init of another schema": (["--mode", "joint", "--init", str(d["primitives"])], "wrong schema"),
        "primitives with another K": (["--primitives", str(other_k)], "incompatible K"),
        "dataset without a val split": (["--dataset", str(no_val)], "no val samples"),
        "unknown mode": (["--mode", "both"], "--mode must be imitation or joint"),
    }
    for what, (extra, message) in cases.items():
        out = tmp_path / "model.h5"
        # later options win in typer: the case's --primitives replaces the base one; --dataset is
        # repeatable (several datasets train together), so a case's --dataset takes the base's place
        args = (base[2:] if "--dataset" in extra else base) + extra
        code, _, err = _cli(capsys, "train", *args, "--out", out)
        assert code in (1, 2), what
        lines = err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (what, err)
        assert not out.exists(), what


def test_inspect_shows_the_history_and_draws_it(tmp_path, capsys, imitation_model):
    code, out, err = _cli(capsys, "inspect", imitation_model, "--json", "--png", tmp_path / "history.png")
    assert code == 0, err
    info = json.loads(out)
    assert info["valid"] and info["schema"] == "e2eplan/model"
    assert [h["epoch"] for h in info["summary"]["history"]] == [0, 1]
    img = read_png(tmp_path / "history.png")  # loss | val top-k and safety | val energy and centre error
    assert img.shape[0] > 300 and img.shape[1] > 3 * img.shape[0]
    for centre in (0.19, 0.52, 0.835):  # each panel's curves cross its middle (its legend sits at a side)
        assert colour(img, (centre - 0.02, centre + 0.02, 0.08, 0.85)) > 0


def test_candidate_safety_trains_the_corridors_the_planner_will_optimise(tiny_data):
    """safety_candidates = k: the forward's top-k corridors are PlannerNet.top_k's, the term is the
    mean of the per-corridor safety losses, and its gradient reaches the corridor head even when only
    non-label corridors are unsafe (teacher forcing alone never trains them)."""
    from e2eplan.model import losses
    from e2eplan.train.loop import to_local

    p = train_params("train.safety_candidates=3", "train.weights.candidate_safety=2.0")
    net, train, _ = _sets(tiny_data, p)
    batch = train.batch(np.arange(8))
    args = (batch["depth"], batch["velocity"], batch["acceleration"], batch["goal"])
    out = net(*args, primitive=batch["label_primitive"], candidates=3)
    idx, tc, th = net.top_k(*args, 3)
    assert torch.equal(out[3], idx) and torch.allclose(out[4], tc) and torch.allclose(out[5], th)
    objective = Objective(Mode.IMITATION, p.train, 0.25, 10.0)
    cand = objective.candidate_safety(out[4], out[5], batch)
    ref = torch.stack([losses.safety_loss(to_local(out[4][:, j], batch), out[5][:, j], batch["obstacles"], 0.25) for j in range(3)], 1).mean(1)
    torch.testing.assert_close(cand, ref)
    parts = objective(net, batch)
    assert parts.sums["candidate_safety"] == pytest.approx(float(cand.sum()), rel=1e-5)
    off = Objective(Mode.IMITATION, train_params("train.safety_candidates=0").train, 0.25, 10.0)(net, batch)
    assert float(parts.total) == pytest.approx(float(off.total) + 2.0 * float(cand.mean()), rel=1e-5)
    # push every candidate cube into the ground: the term, alone, moves the corridor head
    net.zero_grad()
    low = dict(batch, z_start=torch.full_like(batch["z_start"], -5.0))
    p0 = train_params("train.safety_candidates=3", "train.weights.safety=0", "train.weights.primitive=0",
                      "train.weights.center=0", "train.weights.size=0")
    Objective(Mode.IMITATION, p0.train, 0.25, 10.0)(net, low).total.backward()
    g = net.corridor_head.mlp[-1].weight.grad
    assert g is not None and float(g.abs().sum()) > 0
