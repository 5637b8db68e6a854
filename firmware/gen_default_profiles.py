"""Write firmware/profiles_default.h, the bundled *test* table the firmware builds with by default.

Four hand-made profiles of 41 knots (5 ms apart) at the default calibration (62.5 kHz PWM, TOP 255,
count_max 186 = 3 N stall force), one with a negative segment. The model hash 000000000000beef
is fake on purpose: these profiles come from no model and must never launch anything real.

    .venv/bin/python firmware/gen_default_profiles.py     # from the repository root
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from learned.deploy.table_format import ProfileTable, pwm_top_for, render_header  # noqa: E402

FAKE_HASH = "000000000000beef"
COUNT_MAX = 186
F_MAX_N = 3.0


def default_table() -> ProfileTable:
    """The bundled test table (deterministic)."""
    k = np.arange(41)
    ramp = np.where(k <= 20, np.round(186 * k / 20), 186)
    ramp[-1] = 0
    tri = np.interp(k, [0, 10, 25, 40], [0, 150, -100, 0]).round()
    sine = np.round(120 * np.sin(2 * np.pi * k / 40))
    step = np.where((k >= 5) & (k < 30), -50, 0)
    counts = np.stack([ramp, tri, sine, step]).astype(np.int64)
    return ProfileTable(
        counts=counts,
        knot_dt_s=0.005,
        pwm_hz=62500.0,
        pwm_top=pwm_top_for(62500.0),
        count_max=COUNT_MAX,
        newtons_per_count=F_MAX_N / COUNT_MAX,
        model_hash=FAKE_HASH,
        target_omega_rad_s=np.array([20.0, 25.0, 30.0, 35.0]),
        target_t_launch_s=np.array([0.10, 0.12, 0.14, 0.16]),
        grid_omega_rad_s=np.array([20.0, 25.0, 30.0, 35.0]),
        grid_t_launch_s=np.array([0.10, 0.12, 0.14, 0.16]),
    )


def main() -> None:
    out = Path(__file__).resolve().parent / "profiles_default.h"
    out.write_text(render_header(default_table()))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
