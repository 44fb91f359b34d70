"""Ingest throughput against the least any ingest must do with the same files, measured in one run.

Baseline per file: rawpy's linear AHD postprocess, conversion to float32, one
uncompressed EXR write. swatchlab adds: hashing the raw file, the saturation
mask, the content hash, fsync + rename, and the catalogue transaction.

    python benchmarks/ingest_throughput.py [--images 20] [--megapixels 12] [--repeats 1]

Prints the time ratio at --jobs 1, images per second at --jobs 1 and 2, bytes
stored per shot, and the EXR compressions as a measured option.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import rawpy

from catalog import Workspace, write_exr
from ingest import IngestSettings, ingest_session, load_session
from ingest.dng_writer import DngExposure, write_dng
from ingest.raw_decode import LINEAR_POSTPROCESS
from ingest.synthetic_capture import mosaic_from_linear, weave_scene


def write_session(folder: Path, images: int, megapixels: float) -> Path:
    width = int(round(np.sqrt(megapixels * 1e6 * 4 / 3) / 2) * 2)
    height = int(round(width * 3 / 4 / 2) * 2)
    rng = np.random.default_rng(0)
    scene = weave_scene(height, width, (0.6, 0.5, 0.3), 30.0)
    lines = [
        'name = "bench"',
        "[reference_exposure]\niso = 100\nexposure_s = 0.01\nf_number = 8.0",
        "[apparatus]\nsample_size_m = [0.05, 0.05]",
        "[camera]\nposition = [0.0, -0.3, 0.3]\ntarget = [0.0, 0.0, 0.0]\nfov_deg = 20.0",
        "[light]\nposition = [0.2, 0.0, 0.4]",
        '[materials.silk]\npreset = "silk"',
    ]
    for i in range(images):
        mosaic = mosaic_from_linear(scene * (0.8 + 0.01 * i), gain=12000.0, read_noise_dn=3.0, rng=rng)
        write_dng(folder / f"shot{i:03d}.dng", mosaic, exposure=DngExposure(100, 0.01, 8.0))
        lines.append(f'[[shots]]\nfile = "shot{i:03d}.dng"\nrole = "sample"\nmaterial = "silk"\nsplit = "fit"')
    (folder / "session.toml").write_text("\n\n".join(lines) + "\n")
    print(f"{images} DNGs of {width} x {height} ({width * height / 1e6:.1f} MP) in {folder}")
    return folder


def baseline(folder: Path, out: Path, *, durable: bool = False) -> list[float]:
    """Bare rawpy postprocess (same demosaic) + float32 + one uncompressed EXR write, per file;
    `durable` adds the fsync that swatchlab's store must do before a row may name the file."""
    seconds = []
    for path in sorted(folder.glob("*.dng")):
        started = time.perf_counter()
        with rawpy.imread(str(path)) as raw:
            rgb16 = raw.postprocess(**LINEAR_POSTPROCESS)
        rgb = np.empty(rgb16.shape, np.float32)
        np.multiply(rgb16, np.float32(1 / 65535), out=rgb, casting="unsafe")
        write_exr(out / f"{path.stem}.exr", {"RGB": rgb})
        if durable:
            fd = os.open(out / f"{path.stem}.exr", os.O_RDONLY)
            os.fsync(fd)
            os.close(fd)
        seconds.append(time.perf_counter() - started)
    return seconds


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


CORES_BUSY: dict[int, list[float]] = {1: [], 2: []}


def swatchlab_ingest(folder: Path, workspace_dir: Path, jobs: int, compression: str = "none"):
    """Wall seconds and bytes stored per shot; records how many cores the run kept busy."""
    shutil.rmtree(workspace_dir, ignore_errors=True)
    session = load_session(folder)
    with Workspace(workspace_dir) as workspace:
        cpu, started = _cpu_seconds(), time.perf_counter()
        report = ingest_session(session, workspace, IngestSettings(demosaic="full", compression=compression, jobs=jobs))
        total = time.perf_counter() - started
        CORES_BUSY.setdefault(jobs, []).append((_cpu_seconds() - cpu) / total)
        stored = workspace.database.execute("SELECT SUM(bytes), COUNT(*) FROM objects").fetchone()
    assert report.failed == 0, [o.error for o in report.shots if o.error]
    return total, stored[0] / len(report.shots)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--images", type=int, default=20)
    parser.add_argument("--megapixels", type=float, default=12.0)
    parser.add_argument("--repeats", type=int, default=1, help="alternating repeats; medians are reported")
    parser.add_argument("--compression-images", type=int, default=3, help="images for the compression table")
    parser.add_argument("--dir", type=Path, default=None, help="scratch folder (default: a temp folder)")
    args = parser.parse_args()

    scratch = Path(tempfile.mkdtemp(prefix="swatchlab-bench-", dir=args.dir))
    try:
        folder = scratch / "session"
        folder.mkdir()
        write_session(folder, args.images, args.megapixels)
        out = scratch / "baseline"
        out.mkdir()
        baseline(folder, out)  # warm the page cache and LibRaw once, untimed
        base_totals, durable_totals, one_totals, two_totals = [], [], [], []
        per_shot_bytes = 0.0
        for _ in range(args.repeats):
            # Each timed phase starts with no dirty pages from the one before (flushed untimed).
            os.sync()
            base_totals.append(sum(baseline(folder, out)))
            os.sync()
            durable_totals.append(sum(baseline(folder, out, durable=True)))
            os.sync()
            total, per_shot_bytes = swatchlab_ingest(folder, scratch / "ws", jobs=1)
            one_totals.append(total)
            os.sync()
            two_totals.append(swatchlab_ingest(folder, scratch / "ws", jobs=2)[0])
        base, durable, one, two = (statistics.median(v) for v in (base_totals, durable_totals, one_totals, two_totals))
        n = args.images
        print(f"\nmachine: {os.cpu_count()} cores; {n} images; medians of {args.repeats} alternating run(s)")
        print("| run | seconds | images/s | ratio |")
        print("| --- | ---: | ---: | ---: |")
        print(f"| baseline: rawpy AHD + float32 + EXR write | {base:.2f} | {n / base:.2f} | 1.00 |")
        print(f"| baseline + fsync of each EXR | {durable:.2f} | {n / durable:.2f} | {durable / base:.2f} |")
        print(f"| swatchlab ingest --jobs 1 | {one:.2f} | {n / one:.2f} | {one / base:.2f} (goal <= 1.25) |")
        print(
            f"| swatchlab ingest --jobs 2 | {two:.2f} | {n / two:.2f} | speed-up {one / two:.2f}x of --jobs 1 (goal >= 1.8) |"
        )
        busy = {jobs: statistics.median(v) for jobs, v in CORES_BUSY.items() if v}
        print(
            f"\ncores busy: --jobs 1 {busy[1]:.2f}, --jobs 2 {busy[2]:.2f} of {os.cpu_count()}. LibRaw's AHD is"
            " OpenMP-parallel and the store overlaps the next decode, so --jobs 1 already uses more than one"
            f" core: --jobs 2 can gain at most about {os.cpu_count() / busy[1]:.2f}x here."
        )
        print(f"\nbytes stored per shot (uncompressed): {per_shot_bytes / 1e6:.1f} MB")

        subset = scratch / "subset"
        subset.mkdir()
        text = (folder / "session.toml").read_text()
        head, *shots = text.split("[[shots]]")
        keep = shots[: args.compression_images]
        for block in keep:
            name = block.split('"')[1]
            shutil.copy(folder / name, subset / name)
        (subset / "session.toml").write_text(head + "".join("[[shots]]" + b for b in keep))
        print(f"\nEXR compression ({len(keep)} images, --jobs 1):")
        print("| compression | seconds/image | MB/shot |")
        print("| --- | ---: | ---: |")
        for compression in ("none", "zip", "zips", "piz"):
            os.sync()
            total, stored = swatchlab_ingest(subset, scratch / "ws", jobs=1, compression=compression)
            print(f"| {compression} | {total / len(keep):.2f} | {stored / 1e6:.1f} |")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
