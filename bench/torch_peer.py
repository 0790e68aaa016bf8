#!/usr/bin/env python3
"""The peer comparison of issue #8: the same TRJ architecture and weights in PyTorch on the
CPU against the Rust path, on the same 32-frame window, on the same machine, in one run.

    cargo build --release -p trj
    python3 -m venv .venv-peer && .venv-peer/bin/pip install torch safetensors numpy
    .venv-peer/bin/python bench/torch_peer.py            # --blob 20 --runs 5 --threads 2

The script runs `trj peer`, which prepares the benchmark blob, runs one window of the
networks (primary posing, both attention encoders, the residual ODE; the per-character
PointNet and the Poisson solve left out of both timings), writes its inputs and outputs and
prints its median time. It then runs the same window with the same weights in PyTorch,
checks that both give the same Jacobians, times it the same way and prints the ratio.
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file

ROOT = Path(__file__).resolve().parent.parent


def dense(w, name, x, bias=True):
    y = x @ w[name + ".weight"].T
    if bias:
        y = y + w[name + ".bias"]
    return y


def time_encoding(frames, window, width):
    t = torch.arange(frames, dtype=torch.float32) / window
    cols = []
    for k in range(width // 2):
        a = math.pi * (2**k) * t
        cols += [torch.sin(a), torch.cos(a)]
    if width % 2 == 1:
        cols.append(t)
    return torch.stack(cols, dim=1)


def character(w, cfg, points, wks, j0):
    h = points
    for l in ("l0", "l1", "l2"):
        h = torch.relu(dense(w, "pointnet." + l, h))
    local = dense(w, "pointnet.out", h)
    glob = local.max(dim=0, keepdim=True).values
    feats = torch.cat([local, glob.expand_as(local), wks], dim=1)
    beta = dense(w, "beta.out", torch.relu(dense(w, "beta.hidden", glob)))
    face = dense(w, "primary.face_in", torch.cat([j0, feats], dim=1))
    return beta, face


def primary(w, cfg, face, poses, j0):
    t, f = poses.shape[0], face.shape[0]
    h = torch.relu(face.unsqueeze(0) + dense(w, "primary.pose_in", poses, bias=False).unsqueeze(1))
    h = torch.relu(dense(w, "primary.h1", h))
    h = torch.relu(dense(w, "primary.h2", h))
    d = dense(w, "primary.out", h)
    if cfg.get("primary_output", "additive") == "left_multiplied":
        d = (d.reshape(t, f, 3, 3) @ j0.reshape(1, f, 3, 3)).reshape(t, f, 9)
    return d + j0.unsqueeze(0)


def encoder(w, cfg, name, jac, times):
    f, n, _ = jac.shape
    heads = cfg["attention_heads"]
    h = dense(w, name + ".input", torch.cat([jac, times.unsqueeze(0).expand(f, n, -1)], dim=2))
    dim = h.shape[2]
    dh = dim // heads
    first = h[:, 0, :]
    q = dense(w, name + ".q", first).reshape(f, heads, 1, dh)
    k = dense(w, name + ".k", h).reshape(f, n, heads, dh).transpose(1, 2)
    v = dense(w, name + ".v", h).reshape(f, n, heads, dh).transpose(1, 2)
    attn = torch.softmax(q @ k.transpose(2, 3) / math.sqrt(dh), dim=-1)
    out = (attn @ v).reshape(f, dim)
    ln = lambda x, n: F.layer_norm(x, (dim,), w[n + ".weight"], w[n + ".bias"], 1e-5)
    x = ln(first + dense(w, name + ".o", out), name + ".norm1")
    y = dense(w, name + ".ff2", torch.relu(dense(w, name + ".ff1", x)))
    return ln(x + y, name + ".norm2")


def residual(w, cfg, jp, j0, beta):
    t, f, _ = jp.shape
    win = cfg["window"]
    times = time_encoding(t, win, cfg["time_dim"])
    e_p = encoder(w, cfg, "attention_p", jp.transpose(0, 1), times)
    prev_times = time_encoding(win, win, cfg["time_dim"])
    e_r = encoder(w, cfg, "attention_r", torch.zeros(f, win, 9), prev_times)
    inputs = torch.cat([j0, e_p, e_r, beta.expand(f, -1)], dim=1)
    h = dense(w, "residual.face_in", inputs).unsqueeze(0) + dense(
        w, "residual.time_in", times, bias=False
    ).unsqueeze(1)
    h = torch.relu(dense(w, "residual.h1", torch.relu(h)))
    vel = dense(w, "residual.out", h)
    dt = 1.0 / win
    # Explicit Euler from J^R = 0 at a sequence start: the state before each step.
    return torch.cumsum(vel, dim=0) * dt - vel * dt


def median_ms(runs, fn):
    samples = []
    for _ in range(runs):
        s = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - s)
    return 1e3 * statistics.median(samples)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default=str(ROOT / "model/weights/trj.safetensors"))
    ap.add_argument("--blob", type=int, default=20)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2, help="threads for both sides")
    ap.add_argument("--trj", default=str(ROOT / "target/release/trj"))
    args = ap.parse_args()

    window_file = ROOT / "target/peer_window.safetensors"
    # The Rust side as `trj::threads::prefer_rayon_threads` sets it: every thread in rayon's
    # pool, candle's own pool off.
    env = {"CANDLE_NUM_THREADS": "1", "RAYON_NUM_THREADS": str(args.threads)}
    rust = subprocess.run(
        [args.trj, "peer", "--weights", args.weights, "--blob", str(args.blob),
         "--runs", str(args.runs), "--out", str(window_file)],
        check=True, capture_output=True, text=True, env={**env, "PATH": "/usr/bin:/bin"},
    )
    report = json.loads(rust.stdout.strip().splitlines()[-1])
    cfg = report["config"]
    if cfg["kind"] != "Trj":
        sys.exit("the peer comparison runs TRJ weights")

    torch.set_num_threads(args.threads)
    w = load_file(args.weights)
    x = load_file(str(window_file))
    with torch.inference_mode():
        beta, face = character(w, cfg, x["points"], x["wks"], x["j0"])

        def window():
            jp = primary(w, cfg, face, x["poses"], x["j0"])
            return jp, residual(w, cfg, jp, x["j0"], beta)

        jp, jr = window()
        err_p = (jp - x["primary"]).abs().max().item()
        err_r = (jr - x["residual"]).abs().max().item()
        window()
        torch_ms = median_ms(args.runs, window)

    rust_ms = report["networks_ms"]
    print(f"machine: {torch.get_num_threads()} threads (torch {torch.__version__}), "
          f"{report['threads']} threads (rayon, for candle)")
    print(f"window: {report['frames']} frames x {report['faces']} faces, networks only "
          f"(f_P, A^P, A^R, f_R)")
    print(f"agreement: max |J^P diff| {err_p:.2e}, max |J^R diff| {err_r:.2e}")
    print(f"Rust (candle): {rust_ms:8.1f} ms")
    print(f"PyTorch:       {torch_ms:8.1f} ms")
    print(f"Rust is {torch_ms / rust_ms:.2f}x the speed of PyTorch (target: at least 2x)")
    if max(err_p, err_r) > 1e-3:
        sys.exit("the two implementations disagree")


if __name__ == "__main__":
    main()
