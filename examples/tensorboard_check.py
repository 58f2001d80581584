"""Look at rlcart's TensorBoard logs as a user does: train two small runs (APG on balance
with a rollout video at every evaluation, PPO on balance with 2 seeds), serve them with
TensorBoard and take screenshots of its Scalars, HParams and Images pages with headless
Chromium (Debian's `chromium` package). A check to run by hand, not a CI step.

    python examples/tensorboard_check.py [--out docs/media/tensorboard] [--port 6123]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = {
    "apg": ("agent=apg", "num_envs=256", "total_steps=256000", "video_every=1"),
    "ppo": ("agent=ppo", "num_envs=64", "total_steps=65536", "num_seeds=2"),
}
PAGES = {"scalars": "#timeseries", "hparams": "#hparams", "images": "#images"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/media/tensorboard")
    parser.add_argument("--port", type=int, default=6123)
    args = parser.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("needs headless Chromium: apt-get install chromium")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "runs"
        for name, overrides in RUNS.items():
            cmd = [sys.executable, str(ROOT / "train.py"), *overrides, "progress=false"]
            subprocess.run([*cmd, f"run_dir={logs / name}"], check=True, cwd=ROOT)
        board = subprocess.Popen(
            [str(Path(sys.executable).with_name("tensorboard")), "--logdir", str(logs)]
            + ["--port", str(args.port), "--bind_all"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            url = f"http://localhost:{args.port}/"
            for _ in range(120):  # wait for it to serve
                try:
                    urllib.request.urlopen(url, timeout=1)
                    break
                except OSError:
                    time.sleep(0.5)
            for page, fragment in PAGES.items():
                shot = out / f"{page}.png"
                # No background networking: this machine's network is closed, and Chromium's
                # own connections (updates, sync) would be refused at every start.
                quiet = ["--disable-quic", "--no-first-run", "--disable-background-networking"]
                quiet += ["--disable-component-update", "--disable-sync"]
                subprocess.run(
                    [browser, "--headless", "--no-sandbox", "--disable-gpu", *quiet]
                    + [f"--user-data-dir={Path(tmp) / 'chromium'}"]
                    + ["--window-size=1600,1000", "--virtual-time-budget=15000"]
                    + [f"--screenshot={shot.resolve()}", url + fragment],
                    check=True,
                    capture_output=True,
                )
                print(f"wrote {shot}")
        finally:
            board.terminate()
            board.wait()


if __name__ == "__main__":
    main()
