"""Faults instead of bad files: real signals, two writers, a full disk, data damaged after conversion, bad
numbers in flags (issue #23; guarantees in docs/failure_behaviour.md).

Every case asserts the exit status, exactly one `ERROR: ...` line that starts its own line and names the
output or the damaged file, no traceback, nothing that looks complete, and every file that existed before
byte-identical. Commands run as real `depth-wm` / `lerobot-train` subprocesses where a signal or a second
process is the point, in-process (`lerobot_depth_wm.cli.main`) otherwise. The full disk is a small tmpfs
mounted by the test where that is allowed (root), else a file-size limit (RLIMIT_FSIZE, EFBIG) in a
subprocess; the method is in the test ids ([tmpfs] or [rlimit]).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fixtures_convert import converted_robolog, write_robolog
from lerobot_depth_wm.cli import main as depth_wm

pytest_plugins = ["hub_fixtures"]

REPO = Path(__file__).parent.parent
DEPTH_WM = [sys.executable, "-m", "lerobot_depth_wm.cli"]
LEROBOT_TRAIN = str(Path(sys.executable).parent / "lerobot-train")
CONVERT = ["--image-size", "32", "--no-progress"]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled",
       "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
TINY_TRAIN = ["--policy.type=depth_lewm", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.image_size=32",
              "--policy.patch_size=8", "--policy.encoder_depth=2", "--policy.encoder_heads=2",
              "--policy.encoder_mlp_dim=64", "--policy.embed_dim=32", "--policy.projector_hidden_dim=64",
              "--policy.predictor_depth=1", "--policy.predictor_heads=2", "--policy.predictor_head_dim=16",
              "--policy.predictor_mlp_dim=64", "--policy.sigreg_num_projections=64", "--dataset.video_backend=pyav",
              "--batch_size=2", "--num_workers=0", "--log_freq=1"]


def _can_mount_tmpfs() -> bool:
    probe = Path(os.environ.get("TMPDIR", "/tmp")) / f"depth-wm-tmpfs-probe-{os.getpid()}"
    probe.mkdir(parents=True, exist_ok=True)
    try:
        ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(probe)], capture_output=True).returncode == 0
        if ok:
            subprocess.run(["umount", str(probe)], check=True)
        return ok
    except (OSError, subprocess.CalledProcessError):
        return False
    finally:
        with contextlib.suppress(OSError):
            probe.rmdir()


FULL_DISK = "tmpfs" if _can_mount_tmpfs() else "rlimit"  # decided once, shown in the test ids


# ----------------------------------------------------------------------------------------------- helpers
def tree(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under `folder` (folders as "dir")."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def one_error(err: str, *fragments: str) -> str:
    """The failure contract on a command's stderr: one ERROR line, at the start of a line, no traceback."""
    assert "Traceback" not in err, err
    assert not re.search(r"[^\n\r]ERROR: ", err), f"an ERROR line runs on after other output:\n{err}"
    errors = [line for line in re.split(r"[\r\n]", err) if line.startswith("ERROR: ")]
    assert len(errors) == 1, err
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    return errors[0]


def run_cli(argv: list[str], capfd) -> tuple[int, str]:
    """`depth-wm ARGV` in-process -> (exit status, stderr)."""
    try:
        rc = depth_wm([str(a) for a in argv])
    except SystemExit as exit_:
        rc = exit_.code
    return rc, capfd.readouterr().err


def _default_signals() -> None:
    """In the child: SIGINT / SIGHUP / SIGTERM at their defaults, as in a terminal. A suite started under nohup
    or as a background job inherits them ignored, and an ignored signal stays ignored (by design)."""
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)


def start(cmd: list[str], log: Path, preexec_fn=None, **kwargs) -> subprocess.Popen:
    def child_setup():
        _default_signals()
        if preexec_fn is not None:
            preexec_fn()

    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as sink:
        return subprocess.Popen([str(c) for c in cmd], stdout=sink, stderr=sink, env=ENV,
                                preexec_fn=child_setup, **kwargs)


def wait_for(condition, what: str, timeout: float = 120.0, proc: subprocess.Popen | None = None) -> None:
    t0 = time.monotonic()
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended (exit {proc.returncode}) before {what}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def lock_file(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


def holds_lock(out: Path, pid: int) -> bool:
    with contextlib.suppress(OSError):
        return lock_file(out).read_text().split(" ")[0] == str(pid)
    return False


def children(pid: int) -> list[int]:
    with contextlib.suppress(OSError):
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return []


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


@contextlib.contextmanager
def lock_holder(out: Path, command: str):
    """A process holding `out`'s lock exactly as a writing command does (safe_write.output_lock)."""
    code = ("import sys\nfrom lerobot_depth_wm.common.safe_write import output_lock\n"
            "with output_lock(sys.argv[1], 'output', sys.argv[2]):\n"
            "    print('held', flush=True)\n    sys.stdin.readline()\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out), command], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        proc.stdin.close()
        proc.wait(30)


@contextlib.contextmanager
def small_disk(folder: Path, size: str):
    """A tmpfs of `size` mounted at `folder` (only with FULL_DISK == "tmpfs")."""
    folder.mkdir(parents=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], check=True)
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def file_size_limit(n_bytes: int):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))
    return limit


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """A robolog folder of 4 episodes x 30 frames (32x40 px): about 0.6 MB converted, ~5 s of work."""
    return write_robolog(tmp_path_factory.mktemp("logs") / "log", n_episodes=4, n=30)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A dataset written by `depth-wm convert` (so with its manifest): 2 episodes x 11 frames."""
    return converted_robolog(tmp_path_factory.mktemp("small"))


@pytest.fixture(scope="module")
def policy(dataset, tmp_path_factory) -> Path:
    from eval_fixtures import save_untrained_policy

    return save_untrained_policy(dataset, tmp_path_factory.mktemp("policy") / "wm")


@pytest.fixture
def damaged(dataset, tmp_path) -> Path:
    """A fresh copy of the converted dataset, to damage."""
    return Path(shutil.copytree(dataset, tmp_path / "field"))


def _data_file(root: Path) -> Path:
    return root / "data" / "chunk-000" / "file-000.parquet"


def _rgb_video(root: Path) -> Path:
    return root / "videos" / "observation.images.rgb" / "chunk-000" / "file-000.mp4"


def _scribble(path: Path, n: int = 300) -> None:
    """`n` (seeded) random bytes written into the middle of `path` (same size): issue #23's damage."""
    import numpy as np

    data = bytearray(path.read_bytes())
    at = len(data) // 3
    data[at:at + n] = np.random.default_rng(23).bytes(n)
    path.write_bytes(bytes(data))


def _truncate_to_a_third(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


def eval_args(policy: Path, data: Path, out: Path) -> list[str]:
    return ["eval", "--policy", f"wm={policy}", "--dataset", f"field={data}", "--metrics", "rollout", "--horizons", "1",
            "--bootstrap", "10", "--no-plots", "--out", str(out)]


# ----------------------------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig, workers", [(signal.SIGTERM, 2), (signal.SIGINT, 1), (signal.SIGKILL, 2)],
                         ids=["SIGTERM-2-workers", "SIGINT", "SIGKILL-2-workers"])
def test_a_signal_mid_convert_leaves_nothing_that_looks_complete(sig, workers, logs, tmp_path, capfd):
    (tmp_path / "notes.txt").write_text("mine")
    before, inputs = tree(tmp_path), tree(logs)
    root = tmp_path / "out"
    proc = start([*DEPTH_WM, "convert", "robolog", logs, "--repo-id", "local/x", "--root", root, *CONVERT,
                  "--workers", workers], tmp_path.parent / f"{tmp_path.name}.log")
    stage = tmp_path / ".out.partial"
    if workers > 1:  # the workers have started and written a shard
        wait_for(lambda: any(stage.glob("shard*/train/meta/info.json")), "a shard in the staging folder", proc=proc)
    else:  # one worker writes its only shard's info.json at its very end: signal at its first file instead
        wait_for(lambda: any(p.is_file() for p in stage.rglob("*")), "a file in the staging folder", proc=proc)
    workers_before = children(proc.pid)
    proc.send_signal(sig)
    rc = proc.wait(60)
    err = (tmp_path.parent / f"{tmp_path.name}.log").read_text()
    assert not root.exists() and tree(logs) == inputs
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL
        wait_for(lambda: not any(alive(p) for p in workers_before), "the workers to die with their parent", 20)
        # What kill -9 leaves is hidden and never complete; the next run takes the lock and rebuilds it.
        assert set(tree(tmp_path)) - set(before) <= {".out.lock", ".out.partial"} | {
            str(p.relative_to(tmp_path)) for p in stage.rglob("*")}
        small = write_robolog(tmp_path.parent / f"{tmp_path.name}_small", n_episodes=1, n=6)  # quick to convert
        rc, err = run_cli(["convert", "robolog", small, "--repo-id", "local/x", "--root", root, *CONVERT, "--workers", "1"], capfd)
        assert rc == 0, err
        assert (root / "meta" / "info.json").is_file() and not stage.exists() and not lock_file(root).exists()
        return
    assert rc == 128 + sig, err
    one_error(err, f"interrupted by {signal.Signals(sig).name}", f"--root {root}")
    assert "leaked semaphore" not in err
    assert tree(tmp_path) == before  # staging folder and lock file gone, nothing else touched
    wait_for(lambda: not any(alive(p) for p in workers_before), "the workers to stop", 20)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL], ids=["SIGTERM", "SIGINT", "SIGKILL"])
def test_a_signal_mid_export_keeps_the_previous_export(sig, policy, tmp_path, capfd):
    out = tmp_path / "merged"
    assert run_cli(["export", policy, out], capfd)[0] == 0
    before = tree(tmp_path)
    log = tmp_path.parent / f"{tmp_path.name}.log"
    proc = start([*DEPTH_WM, "export", policy, out, "--overwrite"], log)
    wait_for(lambda: holds_lock(out, proc.pid), "the export to take its lock", proc=proc)
    proc.send_signal(sig)
    rc = proc.wait(60)
    after = tree(tmp_path)
    assert {k: v for k, v in after.items() if k.startswith("merged")} == {k: v for k, v in before.items()
                                                                          if k.startswith("merged")}
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL
        assert set(after) - set(before) <= {".merged.lock", ".merged.partial"} | {k for k in after if k.startswith(".merged.partial/")}
        rc, err = run_cli(["export", policy, out, "--overwrite"], capfd)  # a stale lock does not block
        assert rc == 0, err
        assert not (tmp_path / ".merged.partial").exists() and not lock_file(out).exists()
        return
    assert rc == 128 + sig
    one_error(log.read_text(), f"interrupted by {signal.Signals(sig).name}", f"OUT_DIR {out}")
    assert after == before


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL], ids=["SIGTERM", "SIGHUP", "SIGKILL"])
def test_a_signal_mid_eval_keeps_the_previous_results(sig, policy, dataset, tmp_path, capfd):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "results.json").write_text('{"previous": true}')
    before = tree(tmp_path)
    log = tmp_path.parent / f"{tmp_path.name}.log"
    proc = start([*DEPTH_WM, *eval_args(policy, dataset, out), "--overwrite"], log)
    wait_for(lambda: holds_lock(out, proc.pid), "the evaluation to take its lock", proc=proc)
    proc.send_signal(sig)  # evaluate() holds the lock from its start: loading, encoding, writing
    rc = proc.wait(60)
    after = {k: v for k, v in tree(tmp_path).items() if not k.startswith("eval/cache/")}  # atomic cache entries
    assert after.pop("eval/cache", "dir") == "dir"
    if sig == signal.SIGKILL:  # what it leaves is hidden and incomplete; the previous results are untouched
        assert rc == -signal.SIGKILL
        assert {k: v for k, v in after.items() if k != ".eval.lock" and ".partial-" not in k} == before
        rc, err = run_cli([*eval_args(policy, dataset, out), "--overwrite"], capfd)  # no stale lock
        assert rc == 0, err
        assert json.loads((out / "results.json").read_text()).get("previous") is None
        assert not lock_file(out).exists() and not list(out.glob(".partial-*"))
        return
    assert rc == 128 + sig
    one_error(log.read_text(), f"interrupted by {signal.Signals(sig).name}", f"--out {out}")
    assert after == before


def test_a_signal_swallowed_where_it_landed_is_still_the_interruption(tmp_path):
    """SIGTERM during numpy's C-extension import comes back as an ImportError (seen mid-export): the writer
    still reports the signal, removes its staging folder, and the command exits 128 + 15."""
    from lerobot_depth_wm.common import safe_write

    out, staging = tmp_path / "out", tmp_path / ".out.partial"

    def import_that_swallows_the_signal():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises Interrupted here
        except KeyboardInterrupt:
            raise ImportError('PyCapsule_Import could not import module "datetime"') from None

    with safe_write.signals_as_interrupt():
        with pytest.raises(safe_write.Interrupted, match=r"interrupted by SIGTERM while writing --out .*out; the partial"):
            with safe_write.writing(out, what="--out", staging=staging):
                staging.mkdir()
                import_that_swallows_the_signal()
        assert not staging.exists() and not out.exists()
    assert safe_write.signal_fired() is None  # the next command starts clean
    with pytest.raises(ImportError):  # without a signal, the same error is just that error
        with safe_write.signals_as_interrupt(), safe_write.writing(out, what="--out"):
            raise ImportError("a real one")


@pytest.mark.slow
def test_sigterm_mid_training_then_resume_finishes(tmp_path, dataset):
    """lerobot-train's own process (LeRobot handles no signal): killed after its first checkpoint, the run
    resumes from `checkpoints/last` and finishes, the policy's step counter continuing."""
    from safetensors import safe_open

    run = tmp_path / "run"
    log = tmp_path / "train.log"
    proc = start([LEROBOT_TRAIN, "--dataset.repo_id=local/field", f"--dataset.root={dataset}", *TINY_TRAIN,
                  "--steps=6", "--save_freq=2", f"--output_dir={run}"], log, cwd=tmp_path)
    first = run / "checkpoints" / "000002" / "pretrained_model" / "train_config.json"
    wait_for(lambda: first.is_file() and (run / "checkpoints" / "last").exists(), "the first checkpoint", 300, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) != 0
    resumed = subprocess.run([LEROBOT_TRAIN, "--resume=true",
                              f"--config_path={run / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}"],
                             capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=600)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    with safe_open(run / "checkpoints" / "000006" / "pretrained_model" / "model.safetensors", framework="pt") as fh:
        assert int(fh.get_tensor("train_step")) == 6


# ----------------------------------------------------------------------------------------------- two writers
def test_two_converts_on_one_root_the_second_fails_at_once(logs, tmp_path, capfd):
    root = tmp_path / "out"
    log = tmp_path.parent / f"{tmp_path.name}.log"
    first = start([*DEPTH_WM, "convert", "robolog", logs, "--repo-id", "local/x", "--root", root, *CONVERT,
                   "--workers", "1"], log)
    wait_for(lambda: holds_lock(root, first.pid), "the first convert to take its lock", proc=first)
    t0 = time.monotonic()
    rc, err = run_cli(["convert", "robolog", logs, "--repo-id", "local/x", "--root", root, *CONVERT, "--workers", "1"], capfd)
    assert rc == 1 and time.monotonic() - t0 < 5
    one_error(err, f"--root {root} is being written by another process (pid {first.pid}, `depth-wm convert`)")
    assert first.wait(120) == 0, log.read_text()
    from dataset_conversion.integrity import check_dataset

    check_dataset(root, warn=pytest.fail)  # the first run's dataset, complete and as its manifest says
    assert not lock_file(root).exists() and not (tmp_path / ".out.partial").exists()


def _second_writer_cases(policy: Path, dataset: Path, tmp: Path) -> list[tuple[str, Path, list[str]]]:
    (tmp / "run").mkdir()
    (tmp / "run" / "curves.jsonl").write_text("")  # what `depth-wm curves` checks before writing
    compare_cfg = tmp / "compare.yaml"
    compare_cfg.write_text(json.dumps({
        "output_dir": str(tmp / "cmp"), "datasets": {"field": {"root": str(dataset)}},
        "train": {"dataset": "field"}, "variants": {"vanilla": {}}, "evaluate": {"datasets": ["field"]}}))
    return [
        ("export", tmp / "merged", ["export", policy, tmp / "merged"]),
        ("eval", tmp / "eval", eval_args(policy, dataset, tmp / "eval")),
        ("monitor", tmp / "mon", ["monitor", policy, dataset, "--calibrate-seconds", "0.5", "--out", tmp / "mon"]),
        ("plan", tmp / "plan", ["plan", "--baselines", "zero", "--episodes", "1", "--max-steps", "2", "--out", tmp / "plan"]),
        ("pull", tmp / "pulled", ["pull", "alice/wm", "--out", tmp / "pulled"]),
        ("compare", tmp / "cmp", ["compare", "--config", compare_cfg]),
        ("curves", tmp / "curves", ["curves", tmp / "run", "--dataset", f"field={dataset}", "--probe-train", "field",
                                    "--out", tmp / "curves"]),
    ]


@pytest.mark.parametrize("kind", ["export", "eval", "monitor", "plan", "pull", "compare", "curves"])
def test_a_second_writer_of_any_output_fails_at_once_naming_the_first(kind, policy, dataset, tmp_path, capfd):
    """The first writer is a process holding the output's lock as every writing command takes it; the
    second is the real command, which must stop before writing anything (the first's files untouched)."""
    name, out, argv = next(c for c in _second_writer_cases(policy, dataset, tmp_path) if c[0] == kind)
    with lock_holder(out, f"depth-wm {kind}") as holder:
        before = tree(tmp_path)
        rc, err = run_cli(argv, capfd)
        assert rc == 1
        one_error(err, f"{out} is being written by another process (pid {holder.pid}, `depth-wm {kind}`)")
        assert tree(tmp_path) == before


# ----------------------------------------------------------------------------------------------- full disk
@pytest.mark.parametrize("method", [FULL_DISK])
def test_convert_onto_a_nearly_full_disk_is_refused_before_any_work(method, logs, tmp_path, capfd):
    if method != "tmpfs":
        pytest.skip("needs a small filesystem (tmpfs mount); the file-size-limit stand-in has no free-space figure")
    with small_disk(tmp_path / "disk", "128k") as disk:
        (disk / "keep.txt").write_text("precious")
        before = tree(disk)
        rc, err = run_cli(["convert", "robolog", logs, "--repo-id", "local/x", "--root", disk / "out", *CONVERT], capfd)
        assert rc == 1
        one_error(err, f"--root {disk / 'out'}: not enough free space", "KiB free", "needed")
        assert tree(disk) == before


@pytest.mark.parametrize("method", [FULL_DISK])
def test_convert_filling_the_disk_midway_is_one_error_and_leaves_nothing(method, logs, tmp_path, capfd):
    argv = ["convert", "robolog", logs, "--repo-id", "local/x", *CONVERT, "--workers", "1"]
    if method == "tmpfs":
        with small_disk(tmp_path / "disk", "512k") as disk:  # passes the estimate, smaller than the ~0.6 MB output
            (disk / "keep.txt").write_text("precious")
            before = tree(disk)
            rc, err = run_cli([*argv, "--root", disk / "out"], capfd)
            assert rc == 1
            one_error(err, f"--root {disk / 'out'}: No space left on device writing {disk}/.out.partial/", "free")
            assert tree(disk) == before
        return
    log = tmp_path / "convert.log"
    (tmp_path / "keep.txt").write_text("precious")
    before = tree(tmp_path)
    proc = start([*DEPTH_WM, *argv, "--root", tmp_path / "out"], log, preexec_fn=file_size_limit(64 << 10))
    assert proc.wait(120) == 1
    one_error(log.read_text(), f"--root {tmp_path / 'out'}: File too large")
    assert {k: v for k, v in tree(tmp_path).items() if k != "convert.log"} == before


@pytest.mark.parametrize("method", [FULL_DISK])
def test_export_on_a_full_disk(method, policy, tmp_path, capfd):
    """Refused before any work when the merged weights do not fit; a write that fails midway (here at a
    file-size limit, inside safetensors) is one error too, and the previous export stays as it was."""
    if method == "tmpfs":
        with small_disk(tmp_path / "disk", "128k") as disk:
            rc, err = run_cli(["export", policy, disk / "merged"], capfd)
            assert rc == 1
            one_error(err, f"OUT_DIR {disk / 'merged'}: not enough free space", "needed")
            assert tree(disk) == {}
    out = tmp_path / "merged"
    assert run_cli(["export", policy, out], capfd)[0] == 0
    before = tree(tmp_path)
    log = tmp_path.parent / f"{tmp_path.name}.log"
    proc = start([*DEPTH_WM, "export", policy, out, "--overwrite"], log, preexec_fn=file_size_limit(64 << 10))
    assert proc.wait(120) == 1
    one_error(log.read_text(), f"OUT_DIR {out}: File too large", "nothing was written there")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("method", [FULL_DISK])
def test_eval_on_a_full_disk(method, policy, dataset, tmp_path, capfd):
    if method != "tmpfs":
        pytest.skip("eval's full-disk case needs a small filesystem (tmpfs mount)")
    with small_disk(tmp_path / "disk", "4k") as disk:  # one page: the first latent cache file does not fit
        out = disk / "eval"
        rc, err = run_cli(eval_args(policy, dataset, out), capfd)
        assert rc == 1
        one_error(err, f"--out {out}: No space left on device")
        assert not (out / "results.json").exists() and not [p for p in disk.rglob("*") if ".tmp" in p.name or ".partial" in p.name]


# ----------------------------------------------------------------------------------------------- damaged data
def test_a_parquet_file_damaged_after_conversion_is_refused_by_every_reader(damaged, policy, tmp_path, capfd):
    data = _data_file(damaged)
    _scribble(data)
    before = tree(tmp_path)
    for argv, label in ((eval_args(policy, damaged, tmp_path / "eval"), "--dataset field"),
                        (["monitor", policy, damaged, "--calibrate-seconds", "0.5", "--out", tmp_path / "mon"], "dataset")):
        rc, err = run_cli(argv, capfd)
        assert rc == 1
        one_error(err, f"{label}: {data}: content differs from what the converter wrote (SHA-256 mismatch)",
                  f"`depth-wm verify {damaged}`")
        assert tree(tmp_path) == before
    rc, err = run_cli(["verify", damaged], capfd)
    assert rc == 1 and f"  {data}: content differs" in err  # (and whatever else the random bytes broke there)
    one_error(err, f"{damaged}: ", "problem(s) in 1 file(s), listed above")
    assert tree(tmp_path) == before


def test_an_mp4_truncated_after_conversion_is_refused_by_eval_and_lerobot_train(damaged, policy, tmp_path, capfd):
    video = _rgb_video(damaged)
    _truncate_to_a_third(video)
    rc, err = run_cli(eval_args(policy, damaged, tmp_path / "eval"), capfd)
    assert rc == 1
    one_error(err, f"{video}: ", "bytes where the converter wrote")
    before = tree(tmp_path)
    run = tmp_path / "run"
    proc = subprocess.run([LEROBOT_TRAIN, "--dataset.repo_id=local/field", f"--dataset.root={damaged}", *TINY_TRAIN,
                           "--steps=2", f"--output_dir={run}"], capture_output=True, text=True, env=ENV, cwd=tmp_path,
                          timeout=600)
    assert proc.returncode == 1
    one_error(proc.stderr, f"--dataset.repo_id=local/field: {video}: ", "Re-convert the dataset")
    assert not run.exists() and tree(tmp_path) == before  # refused before training started


def test_a_dataset_without_a_manifest_is_checked_for_numbers_and_video(tmp_path, capfd):
    """Converted by other tools: no manifest. Non-finite numbers and undecodable episode ranges are still
    found; an intact one passes with a warning that its content could not be verified."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from conftest import write_tiny_dataset
    from dataset_conversion.integrity import DatasetIntegrityError, check_dataset

    ds = write_tiny_dataset(tmp_path / "other", "local/other", n_episodes=2, n_frames=8)
    warnings = []
    check_dataset(ds.root, warn=warnings.append)
    assert len(warnings) == 1 and "content could not be verified" in warnings[0]

    data = _data_file(ds.root)
    table = pq.read_table(data)
    state = np.stack(table.column("observation.state").to_numpy(zero_copy_only=False)).astype(np.float32)
    state[11, 2] = np.inf  # episode 1, frame 3
    column = pa.FixedSizeListArray.from_arrays(pa.array(state.reshape(-1)), 7)
    pq.write_table(table.set_column(table.column_names.index("observation.state"), "observation.state", column), data)
    with pytest.raises(DatasetIntegrityError, match=r"`observation.state` holds 1 non-finite value\(s\) \(inf\), first "
                                                    r"at episode 1, frame 3 \(row 11\)"):
        check_dataset(ds.root, warn=pytest.fail)

    other = write_tiny_dataset(tmp_path / "other2", "local/other2", n_episodes=2, n_frames=8)
    _truncate_to_a_third(_rgb_video(other.root))
    rc, err = run_cli(["verify", other.root], capfd)
    assert rc == 1 and "no meta/depth_wm_manifest.json" in err and "does not decode" in err
    one_error(err, f"{other.root}: ")


def test_the_manifest_survives_a_hub_push_and_verify_downloads_and_checks(dataset, local_hub, monkeypatch, capfd):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_depth_wm.hub.datasets import push_dataset

    push_dataset(dataset, "alice/field")
    assert "meta/depth_wm_manifest.json" in local_hub.server.files("alice/field", repo_type="dataset")
    local_hub.fresh_cache(monkeypatch, "other_machine")
    rc, err = run_cli(["verify", "alice/field"], capfd)
    assert rc == 0, err
    pulled = LeRobotDataset("alice/field", video_backend="pyav")  # LeRobot's own load, manifest beside meta/
    assert pulled.num_frames == LeRobotDataset("local/field", root=dataset, video_backend="pyav").num_frames


# ----------------------------------------------------------------------------------------------- flags, output
@pytest.mark.parametrize("argv, fragment", [
    (["monitor", "{policy}", "{data}", "--out", "{tmp}/m", "--scale", "nan"], "--scale nan: not a finite number"),
    (["monitor", "{policy}", "{data}", "--out", "{tmp}/m", "--percentile", "inf"], "--percentile inf: not a finite number"),
    (["monitor", "{policy}", "{data}", "--out", "{tmp}/m", "--calibrate-seconds", "-1"], "--calibrate-seconds -1: out of range"),
    (["convert", "robolog", "{data}", "--repo-id", "a/b", "--root", "{tmp}/x", "--cmd-timeout", "nan"], "--cmd-timeout nan"),
    (["eval", "--policy", "a={policy}", "--dataset", "b={data}", "--out", "{tmp}/e", "--brightness-delta", "2"],
     "--brightness-delta 2: out of range; give a finite number > 0 and <= 1"),
    (["eval", "--policy", "a={policy}", "--dataset", "b={data}", "--out", "{tmp}/e", "--probe-test-fraction", "inf"],
     "--probe-test-fraction inf: not a finite number"),
], ids=["scale-nan", "percentile-inf", "calibrate-negative", "cmd-timeout-nan", "brightness-2", "fraction-inf"])
def test_non_finite_and_out_of_range_flags_are_usage_errors(argv, fragment, policy, dataset, tmp_path, capfd):
    before = tree(tmp_path)
    argv = [a.replace("{policy}", str(policy)).replace("{data}", str(dataset)).replace("{tmp}", str(tmp_path)) for a in argv]
    rc, err = run_cli(argv, capfd)
    assert rc == 1 and "usage: depth-wm " in err
    one_error(err, fragment)
    assert tree(tmp_path) == before


def test_an_error_during_a_progress_bar_starts_its_own_line(policy, tmp_path, capfd):
    """A dataset without a manifest whose RGB video has one damaged frame mid-episode passes the quick
    pre-check (each episode's first and last frame decode) and fails while eval's encode bar is drawn:
    the ERROR line must not run on after the bar (#23.4)."""
    import av

    from conftest import write_tiny_dataset

    ds = write_tiny_dataset(tmp_path / "other", "local/other", n_episodes=2, n_frames=16)
    video = _rgb_video(ds.root)
    with av.open(str(video)) as container:
        packets = [(p.pos, p.size) for p in container.demux(container.streams.video[0]) if p.size]
    pos, size = packets[8]  # a key frame in the middle of episode 0
    data = bytearray(video.read_bytes())
    data[pos:pos + size] = b"\xff" * size
    video.write_bytes(bytes(data))
    capfd.readouterr()
    av.logging.set_libav_level(av.logging.PANIC)  # the decoder's own complaints would break the line for us
    try:
        rc, err = run_cli(eval_args(policy, ds.root, tmp_path / "eval"), capfd)
    finally:
        av.logging.set_libav_level(av.logging.INFO)
    assert rc == 1 and "encode wm on field" in err  # the bar was drawn
    one_error(err, f"Decoding observation.images.rgb of episode 0", str(video))
    assert not (tmp_path / "eval" / "results.json").exists()
