"""The training loop's pieces: ``train_step`` is one hand-written step of Eq. 7, and the step-based schedule is the
warm-up then the paper's epoch decay at every optimiser step, in the optimiser, the trainer's log and its checkpoint
(the layout of the LambdaLR checkpoints before it, both ways)."""
import copy

import pytest
import torch

import mi_lib.losses as L
from mi_lib.experiments.bench import fake_batch
from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.train.log import read_log
from mi_lib.train.schedule import StepSchedule, epoch_lr, lr_at
from mi_lib.losses import NonFiniteLoss
from mi_lib.train.loop import train
from mi_lib.train.step import train_step

CPU = torch.device("cpu")
SMALL = {"model.width": 8, "data.height": 64, "data.width": 64}


def _model_and_batch(cfg):
    torch.manual_seed(0)
    return build_model(cfg, load_imagenet=False).train(), fake_batch(2, 64, 64, CPU, cfg.model.frame_ids)


def _hand_step(model, batch, optimizer, cfg):
    """One step written out: forward, Eq. 7 with every loss setting of cfg, zero_grad, backward, Adam."""
    t, m = cfg.train, cfg.model
    outputs = model(batch, compute_source_depth=t.gamma > 0)
    terms = L.total(batch, outputs, frame_ids=m.frame_ids, scales=m.scales, tau=t.tau, gamma=t.gamma, alpha=t.alpha,
                    per_pixel_min=t.min_reprojection, automask=t.automask, v1_multiscale=m.recipe.v1_multiscale,
                    consistency_frame=t.consistency_frame)
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    optimizer.step()
    return terms


@pytest.mark.parametrize("gamma", [0.05, 0.0])  # 0: no depth-consistency term, no source depth computed
def test_train_step_is_the_hand_written_step(gamma):
    loss = {"train.alpha": 0.6, "train.tau": 0.01, "train.min_reprojection": False, "train.automask": False,
            "model.recipe.v1_multiscale": True, "train.consistency_frame": "target"}  # not the defaults: the step must
    # pass cfg's, not losses.total's
    cfg = resolve("full", overrides={**SMALL, **loss, "train.gamma": gamma, "train.lr": 1e-3})
    mine, batch = _model_and_batch(cfg)
    hand = copy.deepcopy(mine)
    before = {k: p.detach().clone() for k, p in mine.named_parameters()}
    opt_mine, opt_hand = (torch.optim.Adam(m.parameters(), lr=cfg.train.lr) for m in (mine, hand))
    for step in range(2):  # the second step starts from the first one's gradients and Adam moments
        torch.manual_seed(step)  # the same random draws (tie-break noise, dropout) in both
        got = train_step(mine, batch, opt_mine, cfg)
        torch.manual_seed(step)
        want = _hand_step(hand, batch, opt_hand, cfg)
        assert set(got) == set(want) >= {"loss", "photometric", "smoothness", "consistency", "automask_frac"}
        for k in want:
            assert torch.equal(got[k], want[k]), (step, k)
    theirs = dict(hand.named_parameters())
    for k, p in mine.named_parameters():
        assert torch.equal(p, theirs[k]), k
    assert any(not torch.equal(p, before[k]) for k, p in mine.named_parameters())  # the step moved the weights


def test_train_step_refuses_a_non_finite_loss_before_any_change(monkeypatch):
    cfg = resolve("full", overrides=SMALL)
    model, batch = _model_and_batch(cfg)
    before = {k: p.detach().clone() for k, p in model.named_parameters()}
    real = L.total

    def nan_smoothness(*a, **k):
        t = real(*a, **k)
        t["smoothness"] = t["smoothness"] * float("nan")
        return t
    monkeypatch.setattr(L, "total", nan_smoothness)
    with pytest.raises(NonFiniteLoss, match=r"^term 'smoothness' = nan$"):
        train_step(model, batch, torch.optim.Adam(model.parameters(), lr=1.0), cfg)
    for k, p in model.named_parameters():
        assert p.grad is None and torch.equal(p, before[k]), k


def test_train_step_in_bfloat16_keeps_the_losses_float32():
    cfg = resolve("full", overrides=SMALL)
    model, batch = _model_and_batch(cfg)
    terms = train_step(model, batch, torch.optim.Adam(model.parameters(), lr=1e-4), cfg, half=torch.bfloat16)
    assert terms["loss"].dtype == torch.float32 and torch.isfinite(terms["loss"])


def _paper_rate(k: int, spe: int, warmup: int) -> float:
    """Sec. 4 written out for 0-based step k: 1e-4, x0.1 from epoch 20, times the linear warm-up min(1, (k+1)/N)."""
    rate = 1e-4 if k // spe < 20 else 1e-5
    return rate * (min(1.0, (k + 1) / warmup) if warmup else 1.0)


@pytest.mark.parametrize("warmup", [0, 30])
def test_lr_at_is_the_warmup_then_the_paper_decay_at_every_step(warmup):
    cfg = resolve("full", overrides={"train.diagnostics.warmup_steps": warmup})
    spe = 7
    assert cfg.train.epochs == 40
    for k in range(40 * spe):
        assert lr_at(cfg, k, spe) == pytest.approx(_paper_rate(k, spe, warmup), rel=1e-12), k
        assert lr_at(cfg, k, spe, base=3e-4) == pytest.approx(3 * lr_at(cfg, k, spe), rel=1e-12), k
    assert lr_at(cfg, 20 * spe - 1, spe) == 1e-4 and lr_at(cfg, 20 * spe, spe) == pytest.approx(1e-5, rel=1e-12)


def _two_groups(lr=1e-3, pose_lr=5e-4):
    p, q = torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(3))
    return torch.optim.Adam([{"params": [p], "lr": lr}, {"params": [q], "lr": pose_lr}])


def test_step_schedule_writes_every_group_at_every_step():
    cfg = resolve("full", overrides={"train.lr": 1e-3, "train.lr_decay_epochs": [2, 3], "train.diagnostics.warmup_steps": 8})
    opt, spe = _two_groups(), 4
    schedule = StepSchedule(opt, cfg, spe)
    assert schedule.base_lrs == [1e-3, 5e-4] and [g["initial_lr"] for g in opt.param_groups] == [1e-3, 5e-4]
    for k in range(6 * spe):
        assert schedule.set(k) == opt.param_groups[0]["lr"] == lr_at(cfg, k, spe)
        assert opt.param_groups[1]["lr"] == lr_at(cfg, k, spe, base=5e-4)
        assert schedule.epoch == k // spe
    assert [schedule.set(k) for k in (0, 3, 7)] == pytest.approx([1.25e-4, 5e-4, 1e-3])  # the warm-up ramp
    assert schedule.set(2 * spe) == pytest.approx(1e-4) and schedule.set(3 * spe) == pytest.approx(1e-5)


def _lambdalr(opt, cfg, epochs: int):
    """The trainer's scheduler before StepSchedule: a LambdaLR over epochs, stepped ``epochs`` times."""
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: epoch_lr(cfg, e) / cfg.train.lr)
    for _ in range(epochs):
        opt.step()
        sched.step()
    return sched


@pytest.mark.parametrize("epoch", [0, 1, 3])
def test_schedule_state_is_the_lambdalr_checkpoint_layout_both_ways(epoch):
    cfg = resolve("full", overrides={"train.lr": 1e-3, "train.lr_decay_epochs": [1, 3], "train.diagnostics.warmup_steps": 2})
    spe = 5
    old = _lambdalr(_two_groups(), cfg, epoch)
    new = StepSchedule(_two_groups(), cfg, spe)
    new.set(epoch * spe + 2)
    ours, theirs = new.state_dict(), old.state_dict()
    assert {"base_lrs", "last_epoch", "_last_lr", "lr_lambdas"} <= set(ours)
    assert {k: v for k, v in ours.items() if k in theirs} == {k: theirs[k] for k in ours if k in theirs}
    # a checkpoint written here resumes on the old trainer: its LambdaLR reads the state, then steps on
    opt = _two_groups()
    reader = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: epoch_lr(cfg, e) / cfg.train.lr)
    reader.load_state_dict(ours)
    assert reader.get_last_lr() == theirs["_last_lr"]
    opt.step()
    reader.step()
    assert reader.get_last_lr() == [b * (epoch_lr(cfg, epoch + 1) / cfg.train.lr) for b in (1e-3, 5e-4)]
    # and an old checkpoint's LambdaLR state resumes here: its base rates and epoch
    back = StepSchedule(_two_groups(), cfg, spe)
    back.load_state_dict(theirs)
    assert back.base_lrs == [1e-3, 5e-4] and back.epoch == epoch and back.state_dict() == ours


def test_the_trainer_logs_the_schedule_at_every_step(tmp_path):
    """log.csv's lr of step k (1-based) is lr_at of step k - 1, through the warm-up and across the decay."""
    over = {"data.height": 64, "data.width": 64, "data.num_scenes": 2, "data.frames_per_scene": 6,
            "data.val_scenes": 1, "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000,
            "model.width": 8, "train.threads": 1, "train.val_every": -1, "train.max_steps": 10, "train.lr": 1e-3,
            "train.diagnostics.warmup_steps": 6, "train.lr_decay_epochs": [1], "train.out_dir": str(tmp_path / "run")}
    cfg = resolve("full", overrides=over)
    train(cfg, progress=False)
    rows = read_log(tmp_path / "run" / "log.csv")
    spe = 4  # 2 scenes x 4 triplets, batch 2
    assert [r["epoch"] for r in rows] == [0] * 4 + [1] * 4 + [2] * 2
    assert [r["lr"] for r in rows] == [lr_at(cfg, k, spe) for k in range(10)]
    assert rows[4]["lr"] == pytest.approx(1e-4 * 5 / 6) and rows[9]["lr"] == pytest.approx(1e-4)
