#!/usr/bin/env python3
"""Per-frame time of the official PyTorch SAM2 video predictor vs `gallop`, same inputs, same threads.

Issue 5 item 9. Never run by CI. Needs the venv of README.md and, for the Rust half, a release
build of `gallop` (`cargo build --release -p gallop`).

  tools/sam2-reference/.venv/bin/python tools/sam2-reference/bench.py [--frames 10] [--threads 2]

Steps:
 1. writes the inputs once into --work (default tools/sam2-reference/out/bench, git-ignored): the
    FULL sam2.1 tiny architecture (official configs/sam2.1/sam2.1_hiera_t.yaml, image size 1024, no
    overrides but the predictor target and fill_hole_area=0) with seeded, perturbed random weights
    (as make_fixtures.py does), `config.yaml`, `weights.safetensors`, a synthetic clip `frames.npy`
    (T x 3 x 1024 x 1024) and `prompts.json` (one object, one click on frame 0);
 2. PyTorch: a child process under `/usr/bin/time -v` builds the model from that config.yaml +
    weights and times `propagate_in_video` frame by frame (time between successive yields; frame 0,
    whose decode happens in add_new_points_or_box, is reported apart) -> python.json;
 3. Rust: `gallop bench sam2 --config .. --checkpoint .. --frames .. --prompts .. --threads K
    --warmup 1 --json rust.json` under `/usr/bin/time -v` (its memory-flatness run in the first
    round only); only if that binary has no `bench sam2` subcommand (an old build) it falls back
    to timing `gallop sam2 predict` (whole run / T, includes loading). A `gallop bench sam2` that
    ran but whose checks failed (memory not flat) is reported as such, with its timings;
 2-3 are repeated --rounds times (default 5, ~10 min at 10 frames), alternating, because this
    machine's speed drifts by 10-20 % over minutes: one PyTorch half followed by one Rust half
    compared two different machine states, and with 2-3 rounds a slow spell in one Rust round
    moved the pooled median by ~5 %. Both halves drop the first tracked frame (warm-up) and are
    compared over the same frames 2..T-1, pooled over the rounds;
 4. prints both per-frame times, the ratio Rust / PyTorch of the pooled medians (target <= 0.8),
    each round's ratio, the CPU-time ratio, the peak RSS of each and the Rust per-stage
    breakdown; exits with status 1 when the target is missed or a Rust check failed.
Both halves run with the same thread count (torch.set_num_threads / --threads, plus
OMP_NUM_THREADS, MKL_NUM_THREADS and RAYON_NUM_THREADS in the environment).
"""

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("TQDM_DISABLE", "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import make_fixtures as mf  # noqa: E402

BENCH_SEED = 7
# Tracked frames dropped as warm-up, in both halves.
WARMUP = 1


def prepare(work, image_size, frames, threads):
    """Write config.yaml, weights.safetensors, frames.npy, prompts.json (skipped if present)."""
    done = work / "inputs.json"
    want = {"image_size": image_size, "frames": frames, "seed": BENCH_SEED}
    if done.exists() and json.loads(done.read_text()) == want:
        return
    import numpy as np

    torch = mf.setup_torch(threads)
    from safetensors.torch import save_file

    overrides = [f"++model.image_size={image_size}", "++model.fill_hole_area=0"]
    _, cfg_yaml = mf.compose_config(mf.BASE_CONFIG, overrides)
    model = mf.build_model(mf.BASE_CONFIG, overrides, BENCH_SEED)
    sd, _ = mf.perturb_state_dict(model, BENCH_SEED, obj_score_bias=1.0)
    scene = mf.Scene(image_size, frames, 3, BENCH_SEED)
    spec = {"prompts": [(0, 1, [(1, 0.4, 1)])]}
    work.mkdir(parents=True, exist_ok=True)
    (work / "config.yaml").write_text(cfg_yaml)
    save_file({k: v.contiguous() for k, v in sd.items()}, str(work / "weights.safetensors"))
    np.save(work / "frames.npy", scene.normalised_frames())
    (work / "prompts.json").write_text(json.dumps(mf.make_prompts(scene, spec), indent=1) + "\n")
    done.write_text(json.dumps(want))
    del model, torch


def python_worker(work, threads, out_json):
    """Runs in the child process: time the official predictor on the prepared inputs."""
    import numpy as np

    torch = mf.setup_torch(threads)
    torch.use_deterministic_algorithms(False)  # time the ordinary kernels
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from safetensors.torch import load_file

    cfg = OmegaConf.load(work / "config.yaml")
    model = instantiate(cfg.model, _recursive_=True).eval()
    model.load_state_dict(load_file(str(work / "weights.safetensors")), strict=True)
    frames = np.load(work / "frames.npy")
    prompts = json.loads((work / "prompts.json").read_text())
    mf.patch_loader(torch, frames)

    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    state = model.init_state(video_path="<synthetic>")
    mf.add_prompts(model, state, prompts)
    t_prev, c_prev = time.perf_counter(), time.process_time()
    first_s = t_prev - t0
    per_frame_s, per_frame_cpu_s = [], []
    for i, _ in enumerate(model.propagate_in_video(state)):
        now, cnow = time.perf_counter(), time.process_time()
        if i == 0:
            first_s += now - t_prev  # frame 0's memory encoding happens in the preflight
        else:
            per_frame_s.append(now - t_prev)
            per_frame_cpu_s.append(cnow - c_prev)
        t_prev, c_prev = now, cnow
    ms = [1000 * s for s in per_frame_s]
    cpu_ms = [1000 * s for s in per_frame_cpu_s]
    res = {
        "image_size": int(cfg.model.image_size),
        "frames": int(frames.shape[0]),
        "threads": threads,
        "per_frame_ms_median": statistics.median(ms),
        "per_frame_ms_mean": statistics.fmean(ms),
        "per_frame_ms": ms,
        # CPU time of the process per frame (all threads): with other work on the machine the wall
        # time is inflated, CPU time / threads is not (for a well-parallelised workload)
        "per_frame_cpu_ms": cpu_ms,
        "per_frame_cpu_ms_median": statistics.median(cpu_ms),
        # frames whose memory bank is full (t >= num_maskmem): the steady per-frame cost
        "steady_from_frame": int(model.num_maskmem),
        "per_frame_ms_median_steady": (
            statistics.median(ms[model.num_maskmem - 1 :]) if len(ms) >= model.num_maskmem else None
        ),
        "per_frame_cpu_ms_median_steady": (
            statistics.median(cpu_ms[model.num_maskmem - 1 :]) if len(cpu_ms) >= model.num_maskmem else None
        ),
        "loadavg_1min_before_after": [load_before, os.getloadavg()[0]],
        "first_frame_ms": 1000 * first_s,
        "torch": torch.__version__,
        "sam2_commit": mf.SAM2_COMMIT,
    }
    Path(out_json).write_text(json.dumps(res, indent=1) + "\n")


def run_timed(cmd, env):
    """Run under /usr/bin/time -v; returns (returncode, wall_s, peak_rss_mib, output)."""
    t0 = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-v"] + cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    rss = int(m.group(1)) / 1024 if m else float("nan")
    return p.returncode, wall, rss, p.stdout + p.stderr


def find_gallop(explicit):
    if explicit:
        return Path(explicit)
    for d in [os.environ.get("CARGO_TARGET_DIR"), str(mf.REPO / "target")]:
        if d and (Path(d) / "release" / "gallop").exists():
            return Path(d) / "release" / "gallop"
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--frames",
        type=int,
        default=10,
        help="clip length T (default %(default)s; >= 8 fills the memory bank)",
    )
    ap.add_argument("--threads", type=int, default=2, help="threads for both halves (default %(default)s)")
    ap.add_argument("--image-size", type=int, default=1024)
    ap.add_argument("--work", type=Path, default=HERE / "out" / "bench")
    ap.add_argument(
        "--gallop", help="path of the gallop binary (default: $CARGO_TARGET_DIR or target/, release)"
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="alternating PyTorch/Rust rounds pooled into the ratio (default %(default)s): the "
        "machine's speed drifts over minutes, and alternating cancels the drift",
    )
    ap.add_argument("--python-only", action="store_true")
    ap.add_argument("--worker-python", metavar="OUT_JSON", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.frames < 2:
        ap.error("--frames must be at least 2 (frame 0 is the prompted frame)")
    if args.worker_python:
        python_worker(args.work, args.threads, args.worker_python)
        return

    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"):
        env[k] = str(args.threads)
    prepare(args.work, args.image_size, args.frames, args.threads)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    gallop = None if args.python_only else find_gallop(args.gallop)
    if not args.python_only and gallop is None:
        print(
            "gallop release binary not found (cargo build --release -p gallop, or --gallop PATH); "
            "printing the PyTorch half only",
            file=sys.stderr,
        )
    py_rounds, rust_rounds, rust_failures, rust_row = [], [], [], None
    py_rss = rust_rss = 0.0
    for rnd in range(args.rounds):
        py, rss = run_python(args, env)
        py_rss = max(py_rss, rss)
        py_rounds.append(py)
        if gallop is not None:
            # The memory-flatness run (200 frames) only once: it does not depend on the round.
            row, failures, r = run_rust(gallop, args, env, flat=(rnd == 0))
            rust_failures += failures
            rust_row, rust_rss = row, max(rust_rss, row[3])
            if r is not None:
                rust_rounds.append(r)
    # Both halves drop their first tracked frame (warm-up: lazy initialisation, first-touch
    # allocations) and are compared over the same frames 2..T-1, pooled over the rounds.
    py_ms = [x for py in py_rounds for x in py["per_frame_ms"][WARMUP:]]
    py_cpu = [x for py in py_rounds for x in py["per_frame_cpu_ms"][WARMUP:]]
    py = py_rounds[-1]
    rows = [("PyTorch (official)", statistics.median(py_ms), statistics.fmean(py_ms), py_rss, "")]
    if rust_row is not None:
        if rust_rounds:
            rust_ms = [x for r in rust_rounds for x in r["per_frame_ms"]]
            rows.append((rust_row[0], statistics.median(rust_ms), statistics.fmean(rust_ms), rust_rss, ""))
        else:
            rows.append(rust_row)

    print(
        f"\nSAM2 per-frame time, sam2.1 tiny architecture at {args.image_size} px, random weights, "
        f"{args.frames} frames (frames {1 + WARMUP}..{args.frames - 1} timed in both, frame 1 a "
        f"warm-up), {args.threads} threads, {args.rounds} alternating round(s) pooled"
    )
    print(f"{'implementation':<24} {'median ms':>10} {'mean ms':>10} {'peak RSS MiB':>13}  note")
    for name, med, mean, rss, note in rows:
        print(f"{name:<24} {med:>10.1f} {mean:>10.1f} {rss:>13.0f}  {note}")
    missed = False
    if len(rows) == 2:
        ratio = rows[1][1] / rows[0][1]
        missed = ratio > 0.8
        verdict = "MISSES" if missed else "meets"
        print(f"ratio Rust / PyTorch (median per frame) = {ratio:.3f}  ({verdict} the <= 0.8 target)")
        for i, (p_r, r_r) in enumerate(zip(py_rounds, rust_rounds)):
            pm = statistics.median(p_r["per_frame_ms"][WARMUP:])
            rm = statistics.median(r_r["per_frame_ms"])
            print(f"  round {i + 1}: PyTorch {pm:.0f} ms, Rust {rm:.0f} ms, ratio {rm / pm:.3f}")
        if rust_rounds:
            r_cpu = [x for r in rust_rounds for x in r.get("per_frame_cpu_ms", [])]
            if r_cpu and py_cpu:
                print(
                    f"CPU time per frame (all threads, median): PyTorch {statistics.median(py_cpu):.0f} ms, "
                    f"Rust {statistics.median(r_cpu):.0f} ms, ratio "
                    f"{statistics.median(r_cpu) / statistics.median(py_cpu):.3f}"
                )
            r = rust_rounds[-1]
            print(f"Rust per-frame ms (last round): {[round(x, 1) for x in r['per_frame_ms']]}")
            if "stages_ms" in r:
                print("Rust stages (median wall ms per frame, last round): " + ", ".join(
                    f"{k} {statistics.median(v):.0f}" for k, v in r["stages_ms"].items() if v))
    print(
        f"PyTorch per-frame ms (last round, frames 1..): {[round(x, 1) for x in py['per_frame_ms']]}; frame 0 (init_state + "
        f"prompt + memory) {py['first_frame_ms']:.0f} ms; torch {py['torch']}"
    )
    if py.get("per_frame_ms_median_steady") is not None:
        print(
            f"PyTorch with a full memory bank (frames >= {py['steady_from_frame']}): median "
            f"{py['per_frame_ms_median_steady']:.0f} ms wall, {py['per_frame_cpu_ms_median_steady']:.0f} ms CPU"
        )
    print(
        f"PyTorch CPU time per frame (all threads) median {py['per_frame_cpu_ms_median']:.0f} ms; "
        f"1-min load average before/after {py['loadavg_1min_before_after']}"
    )
    if max(py["loadavg_1min_before_after"]) > args.threads + 0.5:
        print(
            f"WARNING: the machine was busy (load > {args.threads} threads): wall times are inflated; "
            "rerun when idle, the ratio is only fair if both halves saw the same load"
        )
    for f in rust_failures:
        print(f"FAILED (gallop bench sam2): {f}")
    if missed or rust_failures:
        sys.exit(1)


def run_python(args, env):
    """One PyTorch round in a child process; returns (timings, peak RSS MiB)."""
    py_json = args.work / "python.json"
    rc, wall, py_rss, out = run_timed(
        [
            sys.executable,
            __file__,
            "--work",
            str(args.work),
            "--threads",
            str(args.threads),
            "--worker-python",
            str(py_json),
        ],
        env,
    )
    if rc != 0:
        sys.exit(f"PyTorch half failed (rc {rc}):\n{out[-4000:]}")
    py = json.loads(py_json.read_text())
    py["peak_rss_mib"] = py_rss
    py_json.write_text(json.dumps(py, indent=1) + "\n")
    return py, py_rss


def run_rust(gallop, args, env, flat):
    """One Rust round; returns (table row, failed checks, timings or None)."""
    w = args.work
    rust_json = w / "rust.json"
    common = [
        "--config",
        str(w / "config.yaml"),
        "--checkpoint",
        str(w / "weights.safetensors"),
        "--frames",
        str(w / "frames.npy"),
        "--prompts",
        str(w / "prompts.json"),
    ]
    cmd = [
        str(gallop),
        "bench",
        "sam2",
        *common,
        "--threads",
        str(args.threads),
        "--warmup",
        str(WARMUP),
        "--json",
        str(rust_json),
    ]
    if not flat:
        cmd += ["--flat-frames", "0"]
    if rust_json.exists():
        rust_json.unlink()  # so a stale file is never read as this run's result
    rc, wall, rss, out = run_timed(cmd, env)
    print(out, end="" if out.endswith("\n") else "\n")
    if rust_json.exists():
        # The benchmark ran (it writes the JSON before its checks): a non-zero exit is a failed
        # check (ratio, memory flatness), reported as a failure with the timings it measured.
        r = json.loads(rust_json.read_text())
        failures = []
        if rc != 0:
            m = re.search(r"benchmark checks failed: (.*)", out)
            failures.append(m.group(1).strip() if m else f"exit status {rc}")
        row = ("Rust (gallop bench)", r["per_frame_ms_median"], r["per_frame_ms_mean"], rss, "")
        return row, failures, r
    if rc == 0 or not re.search(r"unrecognized subcommand|unexpected argument", out):
        sys.exit(f"`{' '.join(cmd[:3])}` failed (rc {rc}) without writing {rust_json}:\n{out[-4000:]}")
    print(
        f"`{' '.join(cmd[:3])}` is not in this gallop build (rc {rc}); falling back to `gallop sam2 predict`",
        file=sys.stderr,
    )
    cmd = [str(gallop), "sam2", "predict", *common, "--out", str(w / "rust_out.npz")]
    rc, wall, rss, out = run_timed(cmd, env)
    if rc != 0:
        sys.exit(f"`gallop sam2 predict` failed (rc {rc}):\n{out[-4000:]}")
    per = 1000 * wall / args.frames
    return ("Rust (gallop predict)", per, per, rss, "whole run / T, includes loading"), [], None


if __name__ == "__main__":
    if shutil.which("/usr/bin/time") is None:
        sys.exit("/usr/bin/time is needed (apt-get install time)")
    main()
