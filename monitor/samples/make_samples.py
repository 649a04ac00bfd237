"""Regenerate the bundled samples from the CWRU files (run once by hand; not used at run time).

    python -m monitor.samples.make_samples ../shared/data/cwru

Each sample is the first ``SECONDS`` of the drive-end channel, float32, in an .npz with its metadata.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
from scipy import io as sio

# file stem in the manifest -> (sample name, seconds). 12 kHz files: 2.5 s; the 48 kHz normal: 1.5 s,
# so the four samples stay under 1 MB together.
SAMPLES = {
    "12k_Drive_End_IR007_1_106": ("cwru_ir007_1hp", 2.5),
    "12k_Drive_End_OR007@6_1_131": ("cwru_or007at6_1hp", 2.5),
    "12k_Drive_End_B021_1_223": ("cwru_b021_1hp", 2.5),
    "normal_0_97": ("cwru_normal_0hp", 1.5),
}


def main(data_dir: str) -> None:
    root = Path(data_dir)
    out = Path(__file__).resolve().parent
    with (root / "manifest.csv").open(newline="") as fh:
        rows = {Path(r["file"]).stem: r for r in csv.DictReader(fh)}
    for stem, (name, seconds) in SAMPLES.items():
        row = rows[stem]
        fs = float(row["fs_hz"])
        x = sio.loadmat(root / row["file"])[row["channel_var"]].ravel()[: int(round(seconds * fs))]
        np.savez_compressed(
            out / f"{name}.npz", **{row["channel_var"]: x.astype(np.float32)}, fs=np.float64(fs),
            rpm=np.float64(row["rpm"]), label=np.str_(row["label"]), source_file=np.str_(row["file"]),
            start_s=np.float64(0.0), bearing=np.str_("6205"),
        )
        print(f"{name}.npz: {row['file']} first {seconds} s at {fs:g} Hz")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/cwru")
