"""The cells of STATUS's tables from sweep folders (``sweep.json``).

    python docs/history/scratch-session-19/sweep_cells.py builtin SWEEP [SWEEP ...]
    python docs/history/scratch-session-19/sweep_cells.py scenes SWEEP [SWEEP ...]

``builtin``: success, mean roll tracking [deg], worst and mean ``min_h_geometric`` [m^2],
runs with ``min_h_roll`` < 0, runs past the roll-rate bound in balance. ``scenes``: success,
arrival ratio median / p90, mean roll tracking, runs past the band and by how much at most,
runs past 50 deg/s in balance, runs with slack, worst clearance [m]."""

import json
import sys

import numpy as np


def builtin(root: str) -> str:
    rs = json.load(open(root + "/sweep.json"))
    ok = sum(1 for r in rs if r.get("success"))
    rt = np.mean([r["roll_tracking_rms_deg"] for r in rs if r.get("roll_tracking_rms_deg") is not None])
    hg = [r["min_h_geometric"] for r in rs if r.get("min_h_geometric") is not None]
    past = sum(1 for r in rs if (r.get("min_h_roll") or 0) < 0)
    rate = sum(1 for r in rs if (r.get("max_roll_rate_balance_deg_s") or 0) > r.get("roll_rate_max_deg_s", 50))
    worst = f"{min(hg):.2f} mean {np.mean(hg):.2f}" if hg else "-"
    return f"{root}: {ok}/{len(rs)}, tracking {rt:.3f}, h_geometric worst {worst}, past the band {past}, past the rate bound {rate}"


def scenes(root: str) -> str:
    rs = json.load(open(root + "/sweep.json"))
    ok = sum(1 for r in rs if r.get("success"))
    ar = [r["arrival_ratio"] for r in rs if r.get("arrival_ratio") is not None]
    rt = np.mean([r["roll_tracking_rms_deg"] for r in rs if r.get("roll_tracking_rms_deg") is not None])
    ex = np.array([r["max_roll_deg"] - r["roll_band_deg"][1] for r in rs if r.get("max_roll_deg") is not None])
    rate = sum(1 for r in rs if (r.get("max_roll_rate_balance_deg_s") or 0) > 50)
    slack = sum(1 for r in rs if (r.get("slack_cycles") or 0) > 0)
    cl = min(r["min_clearance_m"] for r in rs if r.get("min_clearance_m") is not None)
    return (f"{root}: {ok}/{len(rs)}, arrival {np.median(ar):.2f} / {np.percentile(ar, 90):.2f}, tracking {rt:.3f}, "
            f"past the band {(ex > 0).sum()} (max {ex.max():.2f} deg), past 50 deg/s {rate}, slack {slack}, clearance {cl:.2f}")


if __name__ == "__main__":
    kind, roots = sys.argv[1], sys.argv[2:]
    for root in roots:
        print(builtin(root) if kind == "builtin" else scenes(root))
