"""`lerobot-train` of depth_lewm under faults (guarantees in docs/failure_behaviour.md, "lerobot-train").

Real `lerobot-train` subprocesses on a dataset written by `depth-wm convert`, with the tiny model of
tests/test_faults.py: kill -9 while a checkpoint is being written (the first, and a later one), a real tmpfs
that fills at a checkpoint, two trainers on one run, a video removed while the run trains. Each case asserts
the exit status, the one `ERROR:` line (no traceback), that the checkpoint before the fault is complete and
loads, and that the run then finishes at its last step with every step in curves.jsonl once.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from test_faults import ENV, FULL_DISK, LEROBOT_TRAIN, TINY_TRAIN, lock_file, one_error, small_disk, start, wait_for

from lerobot_depth_wm.train.checkpoints import checkpoint_problem
from lerobot_depth_wm.train.curves import CURVES_FILE, read_curves, truncate_after


# ----------------------------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A dataset written by `depth-wm convert` (with its manifest): 2 episodes x 11 frames."""
    from fixtures_convert import converted_robolog

    return converted_robolog(tmp_path_factory.mktemp("small"))


def train(dataset: Path, out: Path, steps: int, save_freq: int, *extra: str) -> list[str]:
    return [LEROBOT_TRAIN, "--dataset.repo_id=local/field", f"--dataset.root={dataset}", *TINY_TRAIN,
            f"--steps={steps}", f"--save_freq={save_freq}", f"--output_dir={out}", *extra]


def resume(out: Path, *extra: str) -> list[str]:
    return [LEROBOT_TRAIN, "--resume=true",
            f"--config_path={out / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}", *extra]


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=ENV, cwd=cwd, timeout=600)


def kill_while_writing(proc: subprocess.Popen, out: Path, step: int) -> None:
    """kill -9 `proc` while checkpoint `step` is in its staging folder (polled every 2 ms: the write takes
    ~0.1 s), and check that it died there, before the checkpoint was published."""
    partial, final = out / "checkpoints" / f".{step:06d}.partial", out / "checkpoints" / f"{step:06d}"
    t0 = time.monotonic()
    while not partial.exists():
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before checkpoint {step}"
        assert time.monotonic() - t0 < 300, f"checkpoint {step} was never written"
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(60) == -signal.SIGKILL
    assert partial.is_dir() and not final.exists(), "the checkpoint was published before the kill landed"


def assert_loads(checkpoint: Path, step: int) -> None:
    """A complete checkpoint: its manifest matches, the policy loads strictly and has trained `step` steps."""
    from lerobot_depth_wm import DepthLewmPolicy

    assert checkpoint_problem(checkpoint) is None
    policy = DepthLewmPolicy.from_pretrained(checkpoint / "pretrained_model")
    assert int(policy.state_dict()["train_step"]) == step


def curve_steps(out: Path) -> list[int]:
    """The step of every line of curves.jsonl, as written (no de-duplication)."""
    return [json.loads(line)["step"] for line in (out / CURVES_FILE).read_text().splitlines()]


def last_step(out: Path) -> int:
    return int((out / "checkpoints" / "last").resolve().name)


# ----------------------------------------------------------------------------------------------- curves
def test_a_resume_drops_the_curve_lines_after_its_checkpoint(tmp_path):
    """What a killed run leaves (steps past its checkpoint, a line cut short) is dropped atomically."""
    path = tmp_path / CURVES_FILE
    path.write_text("".join(json.dumps({"step": s, "wall_s": 0.0, "pred_loss": 0.1 * s}) + "\n" for s in range(1, 6))
                    + '{"step": 6, "wall_s": 0.0, "pred_lo')
    assert [r["step"] for r in read_curves(path)] == [1, 2, 3, 4, 5]  # the torn line is not a step
    truncate_after(path, 3)
    assert curve_steps(tmp_path) == [1, 2, 3] and [p.name for p in tmp_path.iterdir()] == [CURVES_FILE]
    before = path.read_bytes()
    truncate_after(path, 3)
    assert path.read_bytes() == before


# ----------------------------------------------------------------------------------------------- kill -9
@pytest.mark.slow
def test_kill_9_while_the_first_checkpoint_is_written_then_resume_is_one_line(dataset, tmp_path):
    out = tmp_path / "run"
    kill_while_writing(start(train(dataset, out, 4, 2), tmp_path / "train.log", cwd=tmp_path), out, 2)
    resumed = run(resume(out), tmp_path)
    assert resumed.returncode == 1
    one_error(resumed.stderr, f"--resume=true: {out} holds no complete checkpoint to resume from",
              f"{out}/checkpoints/.000002.partial was being written", "Start the run again without --resume")
    assert not lock_file(out).exists()
    shutil.rmtree(out)  # what the line says to do
    again = run(train(dataset, out, 4, 2), tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert_loads(out / "checkpoints" / "000004", 4)
    assert curve_steps(out) == [1, 2, 3, 4]


@pytest.mark.slow
def test_kill_9_while_a_later_checkpoint_is_written_resumes_from_the_one_before(dataset, tmp_path):
    out = tmp_path / "run"
    kill_while_writing(start(train(dataset, out, 6, 2), tmp_path / "train.log", cwd=tmp_path), out, 4)
    assert last_step(out) == 2
    assert_loads(out / "checkpoints" / "000002", 2)
    assert max(curve_steps(out)) >= 3  # the killed run logged past its checkpoint

    resumed = run(resume(out), tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "Traceback" not in resumed.stderr
    assert last_step(out) == 6
    assert_loads(out / "checkpoints" / "000006", 6)
    assert curve_steps(out) == [1, 2, 3, 4, 5, 6]  # each step once, the re-trained ones as re-trained
    assert not list((out / "checkpoints").glob(".*")) and not lock_file(out).exists()

    # A checkpoint damaged after it was written is refused by name, not loaded.
    weights = out / "checkpoints" / "000006" / "pretrained_model" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    damaged = run(resume(out, "--steps=8"), tmp_path)
    assert damaged.returncode == 1
    one_error(damaged.stderr, f"checkpoint {out / 'checkpoints' / '000006'} is incomplete: "
                              "pretrained_model/model.safetensors has", "Resume from the newest complete one",
              str(out / "checkpoints" / "000004" / "pretrained_model" / "train_config.json"))


# ----------------------------------------------------------------------------------------------- one trainer
@pytest.mark.slow
def test_a_second_trainer_of_a_running_run_fails_at_once_naming_the_first(dataset, tmp_path):
    """A requeued job (`--resume=true`) while the old one still trains: the second stops before any work,
    the first finishes untouched. The first is paused (SIGSTOP, its lock held) while the second tries, so
    the second meets it mid-run however slow its start-up is."""
    out = tmp_path / "run"
    first = start(train(dataset, out, 100, 50), tmp_path / "first.log", cwd=tmp_path)
    wait_for(lambda: (out / "checkpoints" / "last").exists(), "the first checkpoint", 300, first)
    first.send_signal(signal.SIGSTOP)
    try:
        second = run(resume(out), tmp_path)
        assert second.returncode == 1
        one_error(second.stderr, f"--output_dir {out} is being written by another process (pid {first.pid}, "
                                 "`lerobot-train`)")
        assert "Creating dataset" not in second.stdout + second.stderr, "the second run started work"
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(600) == 0, (tmp_path / "first.log").read_text()[-3000:]
    assert_loads(out / "checkpoints" / "000100", 100)
    assert curve_steps(out) == list(range(1, 101))
    assert not lock_file(out).exists()


# ----------------------------------------------------------------------------------------------- full disk
@pytest.mark.slow
@pytest.mark.parametrize("method", [FULL_DISK])
def test_a_full_disk_at_a_checkpoint_keeps_the_previous_one(method, dataset, tmp_path):
    """A 1.6 MB tmpfs holds the first checkpoint (~1.1 MB), not the second beside it. After more space the
    run resumes from the first and finishes."""
    if method != "tmpfs":
        pytest.skip("needs a small filesystem (tmpfs mount)")
    with small_disk(tmp_path / "disk", "1600k") as disk:
        out = disk / "run"
        full = run(train(dataset, out, 6, 2), tmp_path)
        assert full.returncode == 1
        one_error(full.stderr, f"--output_dir {out}: checkpoint 000004 could not be written: No space left on device;",
                  "KiB is free now that it was removed", "The previous checkpoint (000002, ", "and `last` are intact",
                  "--resume=true")
        assert last_step(out) == 2 and sorted(p.name for p in (out / "checkpoints").iterdir()) == ["000002", "last"]
        assert_loads(out / "checkpoints" / "000002", 2)

        subprocess.run(["mount", "-o", "remount,size=16m", str(disk)], check=True)  # space freed
        resumed = run(resume(out), tmp_path)
        assert resumed.returncode == 0, resumed.stderr[-3000:]
        assert_loads(out / "checkpoints" / "000006", 6)
        assert curve_steps(out) == [1, 2, 3, 4, 5, 6]


# ----------------------------------------------------------------------------------------------- data
def _damage(video: Path, kept: Path) -> None:
    """Everything after the first quarter of `video` overwritten with (seeded) noise, same size (`kept` holds
    the original)."""
    import numpy as np

    data = bytearray(video.read_bytes())
    at = len(data) // 4
    data[at:] = np.random.default_rng(4).bytes(len(data) - at)
    video.write_bytes(bytes(data))


def _remove(video: Path, kept: Path) -> None:
    os.rename(video, kept)


@pytest.mark.slow
@pytest.mark.parametrize("fault, happened", [(_remove, "was removed while the run trained"), (_damage, "no longer decodes")],
                         ids=["removed", "damaged"])
def test_a_video_changed_while_training_is_one_line_and_the_run_resumes(fault, happened, dataset, tmp_path):
    """Removed or damaged after the pre-flight, read in a DataLoader worker (spawned, as lerobot-train starts
    them); restored, the run resumes from its last checkpoint and finishes."""
    data = Path(shutil.copytree(dataset, tmp_path / "field"))
    video = data / "videos" / "observation.images.rgb" / "chunk-000" / "file-000.mp4"
    kept = tmp_path / "kept.mp4"
    shutil.copy2(video, kept)
    out = tmp_path / "run"
    log = tmp_path / "train.log"
    proc = start(train(data, out, 400, 2, "--num_workers=1"), log, cwd=tmp_path)
    wait_for(lambda: (out / "checkpoints" / "last").exists(), "the first checkpoint", 300, proc)
    fault(video, kept)
    assert proc.wait(300) == 1
    one_error(log.read_text(), f"--dataset.repo_id=local/field: {video} (episode ", happened,
              f"`depth-wm verify {data}`", "resume from the last checkpoint, which is intact", "--resume=true")
    done = last_step(out)
    assert_loads(out / "checkpoints" / f"{done:06d}", done)

    os.replace(kept, video)  # restored
    resumed = run(resume(out, f"--steps={done + 2}"), tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert_loads(out / "checkpoints" / f"{done + 2:06d}", done + 2)
    assert curve_steps(out) == list(range(1, done + 3))
