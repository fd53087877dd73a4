"""Markdown table of `vfi eval force` results: one row per file and fit, the
lateral and yaw residuals after one correction (median / p95) and the share
inside the capture range with a yaw that seats.

    python scripts/force_probe_table.py out/force_probes/eval_*/eval.json
"""

import json
import sys

print("| eval | probe | fit | n | lateral median / p95 (mm) | yaw median / p95 (deg) | in zone | probe sim s |")
print("|---|---|---|---|---|---|---|---|")
for path in sys.argv[1:]:
    with open(path) as f:
        r = json.load(f)
    name = path.split("/")[-2]
    b = next(iter(r["figures"].values()))["before"]
    print(f"| {name} | {r['probe']} | none | {r['n']} | {b['lateral_median_mm']} / {b['lateral_p95_mm']} | "
          f"{b['yaw_median_deg']} / {b['yaw_p95_deg']} | {b['in_capture_and_yaw']:.0%} | |")
    for fit, fig in r["figures"].items():
        a = fig["after"]
        print(f"| {name} | {r['probe']} | {fit} | {r['n']} | {a['lateral_median_mm']} / {a['lateral_p95_mm']} | "
              f"{a['yaw_median_deg']} / {a['yaw_p95_deg']} | {a['in_capture_and_yaw']:.0%} | {r.get('probe_sim_s_median')} |")
