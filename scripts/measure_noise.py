"""The belief's noise models from truth-scored campaign records
(vfi.eval.noise; the table policies/noise.py holds and docs/belief.md shows).

    python scripts/measure_noise.py --paths DIR_OR_FILE ... [--out F.json]

Development seeds only: the models are what the policy is tuned with.
"""

import json
from dataclasses import dataclass, field

import tyro

from vfi.eval.noise import main


@dataclass
class Args:
    paths: list[str] = field(default_factory=list)
    """Campaign outputs (every *.jsonl under a directory) or records files."""
    out: str | None = None
    """Write the table here too (refused if the file exists)."""


if __name__ == "__main__":
    a = tyro.cli(Args)
    print(json.dumps(main(a.paths, a.out), allow_nan=False))
