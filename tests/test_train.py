"""The trainer: learning, exact resume after SIGKILL, DDP, non-finite losses, checkpoints."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from distill.config import ConfigError, compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.models import checkpoint as ckpt
from distill.train.trainer import Hooks, TrainingError, train

TINY = ["dataset.size=[48,64]", "dataset.loader.batch_size=4", "model=mobilenetv3_small",
        "trainer.freeze_encoder_epochs=0", "trainer.progress=false",
        "trainer.image_every_steps=null", "trainer.log_every_steps=2"]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "rooms"
    generate(job_from_config(compose("synth", [
        f"out={out}", "scene=rooms", "frames=24", "sequence_length=12", "workers=0",
        "rig.width=64", "rig.height=48", "rig.lidar_increment_deg=10", "val_fraction=0.5"])),
        progress=False)
    return out


def overrides(store, root, *extra):
    return [f"data={store}", f"runs_root={root}", "dataset.loader.num_workers=0", *TINY,
            *extra]


def test_loss_falls_and_everything_is_logged(store, tmp_path):
    seen = []
    cfg = compose("train", overrides(store, tmp_path, "trainer.max_steps=45", "trainer.lr=3e-3",
                                     "trainer.image_every_steps=15"))
    result = train(cfg, Hooks(on_step_end=lambda step, terms: seen.append(terms["berhu"])))
    assert len(seen) == 45 and result["steps"] == 45
    assert sum(seen[-5:]) / 5 < 0.7 * sum(seen[:5]) / 5
    run = tmp_path / "default" / "main"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["val"]["val/images"] == 12 and metrics["val"]["val/rmse"] > 0
    assert (run / "config.yaml").is_file() and (run / "checkpoints" / "best.pt").is_file()
    kept = sorted(p.name for p in (run / "checkpoints").glob("step*.pt"))
    assert len(kept) == 3 and kept == sorted(name for _, name in result["top_k"])  # top-k
    scores = [score for score, _ in result["top_k"]]
    assert ckpt.load(run / "checkpoints" / "best.pt")["state"]["best"] == min(scores)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("train/berhu", "train/ce", "train/smooth", "train/kendall_depth_weight",
                "train/kendall_seg_weight", "train/grad_norm", "train/samples_per_s",
                "train/lr/kendall", "val/rmse", "val/abs_rel", "val/delta1", "val/miou"):
        assert tag in tags, tag
    assert "train/images" in acc.Tags()["images"]
    assert len(acc.Images("val/image_grid")) == 1   # one picture, at the first validation


def _train_until(overrides_list: list[str], kill_at: int | None) -> None:
    """Child process: train, and SIGKILL ourselves right after step ``kill_at``."""
    def die(step, _terms):
        if step == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    train(compose("train", overrides_list), Hooks(on_step_end=die))


def test_sigkill_and_resume_gives_the_uninterrupted_weights(store, tmp_path):
    common = ["dataset.loader.num_workers=2", "aug=deploy", "trainer.max_steps=10",
              "trainer.ckpt_every_steps=4", "trainer.val_every_steps=2",
              "trainer.freeze_encoder_epochs=1", "trainer.encoder_init=pretrained",
              "trainer.ema=true", "+model.backbone_kwargs.drop_path_rate=0.2"]
    a = overrides(store, tmp_path / "a", *common)
    b = overrides(store, tmp_path / "b", *common)
    ctx = mp.get_context("spawn")
    for args, kill in ((a, None), (b, 5)):
        p = ctx.Process(target=_train_until, args=(args, kill))
        p.start()
        p.join(300)
        assert p.exitcode == (-signal.SIGKILL if kill else 0)
    last_b = ckpt.load(tmp_path / "b" / "default" / "main" / "checkpoints" / "last.pt")
    assert last_b["state"]["step"] == 4  # killed at step 5: the step-4 checkpoint survives
    result = train(compose("train", b))  # resume=auto
    assert result["resumed_from"] and result["steps"] == 10
    wa = ckpt.load(tmp_path / "a" / "default" / "main" / "checkpoints" / "last.pt")
    wb = ckpt.load(tmp_path / "b" / "default" / "main" / "checkpoints" / "last.pt")
    assert wa["state"]["step"] == wb["state"]["step"] == 10
    diff = max((wa["model"][k].float() - wb["model"][k].float()).abs().max().item()
               for k in wa["model"])
    assert diff <= 1e-6
    for k in wa["objective"]:
        assert torch.equal(wa["objective"][k], wb["objective"][k])
    for k in wa["ema"]:
        assert (wa["ema"][k].float() - wb["ema"][k].float()).abs().max() <= 1e-6, k
    moments = [(sa["exp_avg"] - sb["exp_avg"]).abs().max().item()
               for sa, sb in zip(wa["optimizer"]["state"].values(),
                                 wb["optimizer"]["state"].values(), strict=True)]
    assert max(moments) <= 1e-6
    assert wa["state"]["top_k"] == wb["state"]["top_k"] and len(wa["state"]["top_k"]) == 3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_processes_end_with_identical_weights(store, tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(_free_port()),
           "-m", "distill", "train", *overrides(store, tmp_path, "trainer.max_steps=4",
                                                "dataset.loader.batch_size=2",
                                                "trainer.freeze_encoder_epochs=1",
                                                "trainer.encoder_init=pretrained")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    metrics = json.loads((tmp_path / "default" / "main" / "metrics.json").read_text())
    assert metrics["world_size"] == 2 and metrics["steps"] == 4  # across the unfreeze
    assert metrics["ddp_max_weight_difference"] == 0.0
    assert metrics["val"]["val/images"] == 12  # both ranks' validation shards summed


def test_nonfinite_losses_are_skipped_then_stop_the_run(store, tmp_path):
    def poison(steps):
        def hook(batch, step):
            if step in steps:
                batch = {**batch, "image": batch["image"] * float("nan")}
            return batch
        return hook

    result = train(compose("train", overrides(store, tmp_path / "ok", "trainer.max_steps=6")),
                   Hooks(on_batch=poison({1, 2})))
    assert result["skipped_nonfinite"] == 2 and result["steps"] == 6
    assert result["val"]["val/images"] == 12  # the skipped forwards left no NaN behind
    cfg = compose("train", overrides(store, tmp_path / "bad", "trainer.max_steps=20",
                                     "trainer.max_nonfinite_in_row=3"))
    with pytest.raises(TrainingError, match="3 non-finite losses or gradients in a row"):
        train(cfg, Hooks(on_batch=poison(set(range(2, 20)))))
    last = ckpt.load(tmp_path / "bad" / "default" / "main" / "checkpoints" / "last.pt")
    assert last["state"]["step"] == 5 and last["state"]["skipped_nonfinite"] == 3
    assert last["scheduler"]["last_epoch"] == 5  # consistent with the step for a resume
    assert all(torch.isfinite(v).all() for v in last["model"].values())


def test_init_from_and_bad_checkpoints(store, tmp_path):
    base = overrides(store, tmp_path, "trainer.max_steps=1", "experiment=e")
    train(compose("train", [*base, "phase=first"]))
    good = tmp_path / "e" / "first" / "checkpoints" / "best.pt"  # a phase gives its best
    r = train(compose("train", [*base, "phase=second", "init_from=first"]))
    assert r["init_from"]["path"] == str(good) and r["init_from"]["missing"] == []
    bad = tmp_path / "bad.pt"
    bad.write_bytes(good.read_bytes()[:1000])
    for content, message in ((None, "not a readable checkpoint"),
                             (b"hello", "not a readable checkpoint")):
        if content is not None:
            bad.write_bytes(content)
        with pytest.raises(ckpt.CheckpointError, match=message) as e:
            train(compose("train", [*base, "phase=third", f"init_from={bad}"]))
        assert str(bad) in str(e.value)
    torch.save({"weights": torch.ones(2)}, bad)
    with pytest.raises(ckpt.CheckpointError, match="not a bootstrap-distill checkpoint"):
        train(compose("train", [*base, "phase=third", f"init_from={bad}"]))
    from distill.models import StudentConfig, build_student

    other = build_student(StudentConfig(backbone="efficientvit_b1"))
    ckpt.save(bad, {"model": other.state_dict()})
    with pytest.raises(ckpt.CheckpointError, match="another architecture"):
        train(compose("train", [*base, "phase=third", f"init_from={bad}"]))
    with pytest.raises(ckpt.CheckpointError, match="neither a checkpoint file nor"):
        train(compose("train", [*base, "phase=third", "init_from=nophase"]))


def test_the_encoder_is_frozen_only_when_it_starts_from_weights(store, tmp_path, caplog):
    """A random encoder trains from step 0 at the decoders' lr; one warm-started from a
    checkpoint (init_from) is frozen for its first epochs and then runs at lr x0.1."""
    caplog.set_level("INFO", logger="distill")
    base = overrides(store, tmp_path, "trainer.max_steps=2", "experiment=e",
                     "trainer.freeze_encoder_epochs=1", "trainer.val_every_epochs=null")
    first = train(compose("train", [*base, "phase=first"]))
    assert first["encoder"] == {"init": "random", "source": None, "freeze_epochs": 0,
                                "lr_mult": 1.0}
    assert "encoder: random init -> trained from step 0 at lr x1" in caplog.text
    caplog.clear()
    init = ckpt.load(tmp_path / "e" / "first" / "checkpoints" / "last.pt")["model"]
    fresh = train(compose("train", [*base, "phase=fresh", "seed=1"]))
    second = train(compose("train", [*base, "phase=second", "init_from=first"]))
    assert second["encoder"]["init"] == "pretrained" and second["encoder"]["freeze_epochs"] == 1
    assert second["encoder"]["lr_mult"] == 0.1
    assert "frozen for 1 epoch(s), then lr x0.1" in caplog.text
    warm = ckpt.load(tmp_path / "e" / "second" / "checkpoints" / "last.pt")
    enc = [k for k in init if k.startswith("encoder.") and k.endswith("weight")]
    dec = [k for k in init if k.startswith("depth_decoder.") and k.endswith("weight")]
    # 2 steps inside the first (frozen) epoch: the encoder is the checkpoint's, decoders moved
    assert all(torch.equal(init[k], warm["model"][k]) for k in enc)
    assert any(not torch.equal(init[k], warm["model"][k]) for k in dec)
    lrs = {g["name"]: g["initial_lr"] for g in warm["optimizer"]["param_groups"]}
    assert lrs["encoder.decay"] == pytest.approx(0.1 * lrs["decoder.decay"])
    # the random encoder of a fresh run trained from the first step, at the decoders' lr
    trained = ckpt.load(tmp_path / "e" / "fresh" / "checkpoints" / "last.pt")
    assert fresh["encoder"]["init"] == "random"
    lrs = {g["name"]: g["initial_lr"] for g in trained["optimizer"]["param_groups"]}
    assert lrs["encoder.decay"] == pytest.approx(lrs["decoder.decay"])
    built = train(compose("train", [*base, "phase=forced", "trainer.encoder_init=pretrained"]))
    assert built["encoder"]["source"] == "trainer.encoder_init=pretrained"
    with pytest.raises(ConfigError, match="trainer.encoder_init"):
        train(compose("train", [*base, "phase=bad", "trainer.encoder_init=imagenet"]))


def test_resume_refuses_a_changed_layout_and_never_overwrites(store, tmp_path):
    base = overrides(store, tmp_path, "trainer.max_steps=2")
    train(compose("train", base))
    with pytest.raises(ConfigError, match="a resume must keep the batch size"):
        train(compose("train", [*base, "dataset.loader.batch_size=2", "trainer.max_steps=4"]))
    with pytest.raises(ConfigError, match="holds checkpoints of an earlier run"):
        train(compose("train", [*base, "resume=never"]))


def test_loader_knobs_work_or_say_why_not(store, tmp_path):
    """dataset.loader.drop_last=false and persistent_workers=false cannot apply to training:
    refused before any data is read, with the reason."""
    with pytest.raises(ConfigError, match="dataset.loader.drop_last=false: training always"):
        train(compose("train", overrides(store, tmp_path, "trainer.max_steps=1",
                                         "dataset.loader.drop_last=false")))
    with pytest.raises(ConfigError, match="persistent_workers=false: training keeps"):
        train(compose("train", overrides(store, tmp_path, "trainer.max_steps=1",
                                         "dataset.loader.persistent_workers=false")))


def test_checkpoint_writes_are_atomic(tmp_path):
    path = tmp_path / "last.pt"
    ckpt.save(path, {"model": {"w": torch.ones(3)}})
    with pytest.raises(Exception):  # noqa: B017 - any failure while pickling
        ckpt.save(path, {"model": {"w": torch.zeros(3)}, "bad": lambda: None})
    assert torch.equal(ckpt.load(path)["model"]["w"], torch.ones(3))
    assert sorted(p.name for p in Path(tmp_path).iterdir()) == ["last.pt"]


def test_ema_weights_are_kept_resumed_and_used_for_validation(store, tmp_path, monkeypatch):
    import distill.train.trainer as trainer_mod

    seen = []
    real_validate = trainer_mod.validate

    def recording_validate(model, *args, **kwargs):
        seen.append({k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_validate(model, *args, **kwargs)

    monkeypatch.setattr(trainer_mod, "validate", recording_validate)
    cfg = compose("train", overrides(store, tmp_path, "trainer.max_steps=4", "trainer.ema=true",
                                     "trainer.ema_decay=0.5", "trainer.lr=1e-2"))
    train(cfg)
    last = ckpt.load(tmp_path / "default" / "main" / "checkpoints" / "last.pt")
    ema = {k[len("module."):]: v for k, v in last["ema"].items() if k.startswith("module.")}
    assert int(last["ema"]["n_averaged"]) == 4
    key = next(k for k in last["model"] if k.endswith("weight") and "decoder" in k)
    assert not torch.equal(ema[key], last["model"][key])  # an average, not the weights
    # the last validation saw the EMA weights that were saved, not the raw model's
    assert seen, "no validation ran"
    assert torch.equal(seen[-1][key], ema[key])
    assert not torch.equal(seen[-1][key], last["model"][key])
    cfg2 = compose("train", overrides(store, tmp_path, "trainer.max_steps=6", "trainer.ema=true",
                                      "trainer.ema_decay=0.5", "trainer.lr=1e-2"))
    assert train(cfg2)["resumed_from"]
    again = ckpt.load(tmp_path / "default" / "main" / "checkpoints" / "last.pt")
    assert int(again["ema"]["n_averaged"]) == 6  # the average went on from the checkpoint


@pytest.mark.slow
def test_torch_compile_trains(store, tmp_path):
    """torch.compile compiles the student and objective (minutes on a CPU: slow)."""
    result = train(compose("train", overrides(store, tmp_path, "trainer.max_steps=2",
                                              "trainer.compile=true")))
    assert result["steps"] == 2 and result["skipped_nonfinite"] == 0


def _cli(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "distill", "train", *args]


def _wait_for(path: Path, proc: subprocess.Popen, min_step: int = 1, timeout: float = 240.0):
    """Until ``path`` (last.pt) holds a step >= min_step, while ``proc`` runs."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        if path.is_file():
            try:
                if ckpt.load(path)["state"]["step"] >= min_step:
                    return
            except Exception:  # noqa: BLE001 - caught mid-write: read it again
                pass
        time.sleep(0.2)
    raise AssertionError(f"{path} did not reach step {min_step}")


def test_ctrl_c_saves_resume_says_so_and_a_finished_run_keeps_its_results(store, tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C, loader workers included) saves
    last.pt, says how to resume and exits 130; the next run says where it resumes; a run
    started again when finished keeps metrics.json and adds no event file; SIGTERM gives
    143."""
    args = overrides(store, tmp_path, "trainer.ckpt_every_steps=2",
                     "trainer.val_every_epochs=null")
    workers = [a if a != "dataset.loader.num_workers=0" else "dataset.loader.num_workers=2"
               for a in args]
    run = tmp_path / "default" / "main"
    last = run / "checkpoints" / "last.pt"
    env = {**os.environ, "DISTILL_LOG": "info"}
    p = subprocess.Popen(_cli([*workers, "trainer.max_steps=2000"]), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    _wait_for(last, p)
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    step = ckpt.load(last)["state"]["step"]
    assert f"SIGINT: stopped at step {step} of 2000 and saved {last}" in err
    assert "run the same command again to resume" in err and "Traceback" not in err
    # resumed, said so, and finished
    r = subprocess.run(_cli([*args, f"trainer.max_steps={step + 3}"]), capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resuming from {last} at step {step} of {step + 3}" in r.stderr
    assert "frames, " in r.stderr and "steps per epoch" in r.stderr   # the start banner
    metrics = (run / "metrics.json").read_text()
    assert json.loads(metrics)["steps"] == step + 3
    events = sorted((run / "tb").iterdir())
    # the same command again: finished, results kept
    r = subprocess.run(_cli([*args, f"trainer.max_steps={step + 3}"]), capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0 and "is finished" in r.stderr, r.stderr
    assert (run / "metrics.json").read_text() == metrics
    assert sorted((run / "tb").iterdir()) == events
    # raising max_steps continues it; SIGTERM stops it the same way
    p = subprocess.Popen(_cli([*args, "trainer.max_steps=2000"]), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    _wait_for(last, p, step + 5)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and "SIGTERM: stopped at step" in err, err
    assert f"resuming from {last} at step {step + 3} of 2000" in err


def test_bad_frames_skipped_in_training_are_counted(tmp_path, capsys):
    """dataset.on_error=skip: a corrupt frame is replaced, and the count reaches the result,
    metrics.json and the summary line, also through a loader worker."""
    from conftest import frame_arrays, make_meta

    from distill.cli.main import main
    from distill.data.framestore import FrameStoreWriter

    store = tmp_path / "s"
    with FrameStoreWriter(store, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    bad = store / "seq" / "rgb" / "000001.png"   # in the train split (seq[0:2])
    bad.write_bytes(bad.read_bytes()[:20])
    args = [f"data={store}", f"runs_root={tmp_path}/runs", "model=mobilenetv3_small",
            "dataset.size=[32,32]", "dataset.loader.batch_size=2", "trainer.max_steps=2",
            "trainer.progress=false", "trainer.val_every_epochs=null",
            "trainer.image_every_steps=null", "dataset.on_error=skip",
            "dataset.loader.num_workers=1"]
    assert main(["train", *args]) == 0
    m = json.loads((tmp_path / "runs" / "default" / "main" / "metrics.json").read_text())
    assert m["bad_frames_skipped"] == 2   # the bad frame's item, once per step
    out, err = capsys.readouterr()
    assert "2 bad frames replaced" in out and "replaced a bad frame" in err


def test_auto_precision_is_bf16_only_where_the_cpu_has_bf16(tmp_path, monkeypatch):
    # emulated bf16 autocast is several times slower than fp32 (benchmarks/bench_train.py):
    # auto picks it only where the CPU's flags say it runs natively
    import distill.train.precision as trainer

    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse avx2 avx512f\n")
    assert not trainer.cpu_has_bf16(str(info))
    info.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16\n")
    assert trainer.cpu_has_bf16(str(info))
    info.write_text("flags\t\t: fpu amx_bf16 amx_tile\n")
    assert trainer.cpu_has_bf16(str(info))
    assert not trainer.cpu_has_bf16(str(tmp_path / "missing"))
    cpu = torch.device("cpu")
    monkeypatch.setattr(trainer, "cpu_has_bf16", lambda: False)
    assert trainer.resolve_precision("auto", cpu) is None
    monkeypatch.setattr(trainer, "cpu_has_bf16", lambda: True)
    assert trainer.resolve_precision("auto", cpu) is torch.bfloat16
    assert trainer.resolve_precision("bf16", cpu) is torch.bfloat16    # asked for: as asked
