#!/usr/bin/env python3
"""Rerun single points of committed studies and compare them with the table.

    scripts/reproduce_points.py DATA_DIR [--program PATH] [--work DIR] \
        results/STUDY_DIR:CONFIG_NAME:INDEX [...]

For each CONFIG_NAME (experiments/configs/CONFIG_NAME.toml) and point INDEX
of its grid, the point is swept alone (`diffeoflow sweep --shard INDEX/N`,
N the config's number of points) with the program at hand, and its row is
compared with the same study's row of that index in
results/STUDY_DIR/table.csv by `diffeoflow merge --compare`: every column
but times and provenance, a key the reference predates at its neutral
value. One line per point says "same" or lists the differences; the exit
status is 1 when any point differs or fails to run.

Use it after a change that must keep behaviour (a refactor): a study's
numbers reproduce at the new code version for the points rerun. A point
whose study predates an intended change of behaviour differs for that
reason; the study's README says which changes came after it.
"""
import argparse
import csv
import os
import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def point_count(program, config):
    listing = subprocess.run([program, "sweep", str(config), "--dry-run"], check=True,
                             capture_output=True, text=True).stdout
    return sum(1 for line in listing.splitlines() if line.split(" ", 1)[0].isdigit())


def study_name(config):
    for line in config.read_text().splitlines():
        if line.strip().startswith("name"):
            return line.split("=", 1)[1].strip().strip('"')
    raise SystemExit(f"{config}: no name key")


def write_reference(table, study, index, out):
    with open(table, newline="") as source:
        reader = csv.reader(source)
        header = next(reader)
        rows = [row for row in reader
                if row[header.index("study")] == study and row[header.index("index")] == str(index)]
    if len(rows) != 1:
        raise LookupError(f"{table}: {len(rows)} rows of study {study} with index {index}, not 1 "
                          "(a point shared with another study is stored under that study's name)")
    with open(out, "w", newline="") as target:
        writer = csv.writer(target, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", help="LASA data folder")
    parser.add_argument("points", nargs="+", help="results/STUDY_DIR:CONFIG_NAME:INDEX")
    parser.add_argument("--program", default=str(ROOT / "build/release/experiments/diffeoflow"))
    parser.add_argument("--work", default="/tmp/diffeoflow_reproduce",
                        help="scratch folder, emptied first")
    args = parser.parse_args()
    work = pathlib.Path(args.work)
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    env = dict(os.environ, DIFFEOFLOW_DATA=args.data)
    differing = 0
    for number, spec in enumerate(args.points):
        try:
            study_dir, config_name, index = spec.split(":")
            index = int(index)
        except ValueError:
            raise SystemExit(f"{spec}: expected results/STUDY_DIR:CONFIG_NAME:INDEX")
        config = ROOT / "experiments/configs" / f"{config_name}.toml"
        table = ROOT / study_dir / "table.csv"
        count = point_count(args.program, config)
        if not 0 <= index < count:
            raise SystemExit(f"{spec}: index out of range (the config has {count} points)")
        out = work / f"{number}_{config_name}_{index}"
        reference = work / f"{number}_{config_name}_{index}_reference.csv"
        try:
            write_reference(table, study_name(config), index, reference)
        except LookupError as error:
            differing += 1
            print(f"{spec}: no reference row: {error}")
            continue
        run = subprocess.run([args.program, "sweep", str(config), "--out", str(out),
                              "--shard", f"{index}/{count}", "--jobs", "1"],
                             env=env, capture_output=True, text=True)
        if run.returncode != 0:
            differing += 1
            print(f"{spec}: the sweep failed: {run.stderr.strip().splitlines()[-1:]}")
            continue
        compare = subprocess.run([args.program, "merge", str(out), "--out", str(out),
                                  "--compare", str(reference)],
                                 env=env, capture_output=True, text=True)
        if compare.returncode == 0:
            print(f"{spec}: same")
        else:
            differing += 1
            print(f"{spec}: differs\n{compare.stdout}{compare.stderr}".rstrip())
    sys.exit(1 if differing else 0)


if __name__ == "__main__":
    main()
