"""The picture grid of the camera, lens, road and mounting faults: one frame of `lake` under
each fault at 0.3, 0.6 and 1.0, (the timing faults change when a
frame arrives and when its command acts, not what it shows, so they have no picture).

    .venv/bin/python scripts/fault_gallery.py [--out docs/images/sim_faults.png]

The car is driven 1.5 s by the expert from the same start before the frame is taken, so that
the faults that depend on its motion (motion blur) see it moving.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io.atomic import atomic_output  # noqa: E402
from workbench.sim import EpisodeSpec, ExpertDriver, build_simulator  # noqa: E402
from workbench.sim.weather import EFFECTS  # noqa: E402

INTENSITIES = (0.3, 0.6, 1.0)
TIMING = {name for name, e in EFFECTS.items() if e.latency_at_full_s or e.drop_at_full}
WEATHER = ("fog", "rain", "snow", "night")


def fault_frame(condition: str, start_s: float = 40.0, settle_s: float = 1.5) -> np.ndarray:
    """The frame after the expert has driven ``settle_s`` seconds from ``start_s``."""
    spec = EpisodeSpec(track="lake", condition=condition, start_s=start_s, duration_s=60)
    sim = build_simulator(spec)
    driver = ExpertDriver(sim.track, noise=0.0)
    obs = sim.reset(0)
    for _ in range(int(settle_s * spec.fps)):
        obs = sim.step(driver.act(obs), 0.0)
    assert obs.image is not None
    return obs.image


def _label(image: np.ndarray, text: str) -> np.ndarray:
    # white on a dark box: an outline drawn thicker would advance wider than the text itself
    tile = image.copy()
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    (width, height), base = cv2.getTextSize(text, font, scale, 1)
    cv2.rectangle(tile, (2, 2), (10 + width, 8 + height + base), (0, 0, 0), -1)
    cv2.putText(tile, text, (6, 6 + height), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def fault_grid() -> np.ndarray:
    """Rows of two faults, each at the three intensities (the nominal frame is
    ``docs/images/sim_nominal.png``)."""
    faults = [n for n in EFFECTS if n not in TIMING and n not in WEATHER]
    tiles = []
    for name in faults:
        for i in INTENSITIES:
            tiles.append(_label(fault_frame(f"{name}:{i:g}"), f"{name}:{i:g}"))
    blank = np.zeros_like(tiles[0])
    per_row = 6
    while len(tiles) % per_row:
        tiles.append(blank)
    rows = [np.hstack(tiles[i : i + per_row]) for i in range(0, len(tiles), per_row)]
    return np.vstack(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images/sim_faults.png"))
    args = parser.parse_args(argv)
    grid = fault_grid()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    # the frames at their own pixels (no rescaling: the pixelate blocks, the noise); zlib 9
    ok, png = cv2.imencode(
        ".png", cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9]
    )
    assert ok
    with atomic_output(args.out) as handle:
        handle.write(png.tobytes())
    print(f"{args.out}: {grid.shape[1]}x{grid.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
