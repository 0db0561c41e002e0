#!/usr/bin/env python3
"""Reference values for gallop-signal's ADF test, computed by statsmodels' adfuller.

Writes crates/signal/tests/data/adf_reference.json: each case holds the series itself and
what `adfuller(x, regression="c", autolag="AIC")` returns for it (statistic, MacKinnon
p-value, used lag, nobs, critical values). The Rust test reads the file and compares; CI never
runs Python. Regenerate (deterministic for the fixed seed):

    python3 -m venv .venv && .venv/bin/pip install statsmodels numpy
    .venv/bin/python tools/adf-reference/adf_reference.py
"""

import json
import pathlib
import sys
import warnings

import numpy as np
import statsmodels
from statsmodels.tsa.stattools import adfuller

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates/signal/tests/data/adf_reference.json"


def cases(rng):
    n = 500
    t = np.arange(n) / 12.5  # the pipeline's default analysis rate, 12.5 fps
    e = rng.standard_normal(n)
    yield "random_walk", np.cumsum(e)
    yield "white_noise", rng.standard_normal(n)
    ar = np.zeros(n)
    for i in range(1, n):
        ar[i] = 0.9 * ar[i - 1] + e[i]
    yield "ar1_0.9", ar
    yield "random_walk_drift", np.cumsum(0.2 + rng.standard_normal(n))
    # Galloping-like displacement: a 0.5 Hz sinusoid with a harmonic and sensor noise.
    yield "gallop_sine", 1.0 * np.sin(2 * np.pi * 0.5 * t) + 0.08 * np.sin(2 * np.pi * 1.0 * t + 0.3) + 0.02 * rng.standard_normal(n)
    # Frequency drift 0.40 -> 0.58 Hz with amplitude growth.
    f = 0.40 + 0.18 * t / t[-1]
    phase = 2 * np.pi * np.cumsum(f) / 12.5
    yield "gallop_drift", (1.0 + 0.03 * t) * np.sin(phase) + 0.02 * rng.standard_normal(n)
    # A slow random wander of the mean under the oscillation (non-stationary).
    yield "gallop_wander", np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.cumsum(rng.standard_normal(n))
    yield "short_walk", np.cumsum(rng.standard_normal(40))
    yield "short_noise", rng.standard_normal(25)


def main():
    # statsmodels 0.15 warns that adfuller's tuple return will change; the tuple is what we use.
    warnings.simplefilter("ignore", FutureWarning)
    rng = np.random.default_rng(20261213)
    out = {
        "generator": "tools/adf-reference/adf_reference.py",
        "statsmodels": statsmodels.__version__,
        "numpy": np.__version__,
        "call": 'adfuller(x, regression="c", autolag="AIC")',
        "cases": [],
    }
    for name, x in cases(rng):
        stat, p, lag, nobs, crit, icbest = adfuller(x, regression="c", autolag="AIC")
        out["cases"].append(
            {
                "name": name,
                "x": [float(v) for v in x],
                "statistic": float(stat),
                "p_value": float(p),
                "used_lag": int(lag),
                "nobs": int(nobs),
                "critical_values": [float(crit["1%"]), float(crit["5%"]), float(crit["10%"])],
                "aic": float(icbest),
            }
        )
        print(f"{name:18s} stat {stat:9.4f}  p {p:.4g}  lag {lag:2d}  nobs {nobs}", file=sys.stderr)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
