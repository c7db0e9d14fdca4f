"""DAVE-2 training and driving throughput, in one run.

    .venv/bin/python bench/bench_train.py [--batches 6] [--threads 1]

Prints, per training step of a 128-sample batch: augmentation + preprocessing (numpy/OpenCV)
and forward + backward + Adam (torch), with their ratio, and frames per second of training;
then the per-frame cost of a closed-loop driver: one DAVE-2, a 5-member ensemble (loop over
members), and the MC-Dropout driver with 8 samples. Synthetic 160x320 road frames, so the
figures do not depend on a recorded log.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch

from tests.models.road_logs import road_frame
from workbench.models.augmentation import AugmentConfig, augment_batch
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.models.driving import Dave2Driver
from workbench.models.preprocessing import crop_resize, small_batch_to_tensor
from workbench.models.training import regularisation


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append((time.perf_counter() - started) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    steering = rng.uniform(-0.6, 0.6, 128).astype(np.float32)
    crops = np.stack([crop_resize(road_frame(s)) for s in steering])
    config = AugmentConfig()

    def prepare():
        images, labels = augment_batch(crops, steering, rng, config)
        return small_batch_to_tensor(images), torch.from_numpy(labels)

    model = Dave2()
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)
    x, y = prepare()

    def step():
        loss = torch.nn.functional.mse_loss(model(x).squeeze(1), y) + regularisation(
            model, 0.0, 1e-6
        )
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    step()  # warm-up
    prep_ms = median_ms(prepare, args.batches)
    step_ms = median_ms(step, args.batches)
    total = prep_ms + step_ms
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch 128")
    print(f"augment + preprocess   {prep_ms:8.1f} ms/batch  ({prep_ms / 128:.2f} ms/frame)")
    print(f"forward+backward+Adam  {step_ms:8.1f} ms/batch  ({step_ms / 128:.2f} ms/frame)")
    print(f"data share of a step   {prep_ms / total:8.2f}")
    print(
        f"training throughput    {128 / total * 1e3:8.0f} frames/s  "
        f"(an epoch of 4,000 frames: {4000 / (128 / total * 1e3):.0f} s)"
    )

    obs = SimpleNamespace(image=road_frame(0.1))
    drivers = {
        "one DAVE-2": Dave2Driver([Dave2().eval()], "one", ""),
        "DE5 (loop)": Dave2Driver([Dave2().eval() for _ in range(5)], "de5", ""),
        "MC-Dropout S=8": Dave2Driver(
            [Dave2(Dave2Config(dropout_rate=0.1))], "mcd", "", mc_samples=8
        ),
    }
    print("closed-loop driver, batch 1 (preprocessing included):")
    for name, driver in drivers.items():
        driver.act(obs)
        ms = median_ms(lambda driver=driver: driver.act(obs), 30)
        print(f"  {name:16s} {ms:7.2f} ms/frame  ({1e3 / ms:6.0f} frames/s)")


if __name__ == "__main__":
    main()
