#!/usr/bin/env bash
# Speed before and after, on this machine in one run: a clean release build of BASE and of HEAD
# (each in its own worktree and target directory under target/before-after), then, alternately,
# simulator steps per CPU second, node-set control periods, the main job and the paper profile's
# training with its REPS queries. Not in the test command: it takes about an hour on 2 cores.
#
#   benches/before-after.sh BASE [PAIRS]
#
# PAIRS (default 3) is how many alternating runs of the short benches each build gets. The
# table goes to stdout and to target/before-after/table.md; each run's output beside it.
set -euo pipefail

base=${1:?usage: benches/before-after.sh BASE [PAIRS]}
pairs=${2:-3}
root=$(cd "$(dirname "$0")/.." && pwd)
out=$root/target/before-after
mkdir -p "$out"
git -C "$root" rev-parse --verify --quiet "$base^{commit}" > /dev/null ||
    { echo "before-after: $base is not a commit of $root" >&2; exit 2; }

# DDS stays on this machine, on a domain no test uses.
export ROS_DOMAIN_ID=91 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RUST_LOG=error

for tag in base head; do
    rev=$base
    [[ $tag == head ]] && rev=HEAD
    dir=$out/$tag
    git -C "$root" worktree remove --force "$dir" 2> /dev/null || rm -rf "$dir"
    git -C "$root" worktree add --detach "$dir" "$rev" > /dev/null
    git -C "$dir" rev-parse --short HEAD > "$out/$tag.rev"
done

# Wall and CPU seconds of a command, as "wall cpu".
timed() {
    local log=$1
    shift
    /usr/bin/time -f "%e %U %S" -o "$log.time" "$@" > "$log" 2> "$log.err"
    awk '{ printf "%.1f %.1f", $1, $2 + $3 }' "$log.time"
}

echo "building (clean, one after the other)..." >&2
for tag in base head; do
    # The build the README's main job starts with; the node-set bench (an example) after it.
    (cd "$out/$tag" && timed "$out/$tag.build.log" cargo build --release --locked) \
        > "$out/$tag.build"
    (cd "$out/$tag" && cargo build --release --locked -p reskill_nodes --example node_set_bench \
        > "$out/$tag.examples.log" 2>&1)
done

echo "simulator and node set, $pairs alternating pairs..." >&2
for i in $(seq "$pairs"); do
    for tag in base head; do
        bin=$out/$tag/target/release
        "$bin/reskill" bench sim --episodes 40 --threads 1 --json > "$out/$tag.sim.$i.json"
        (cd "$out/$tag" && "$bin/examples/node_set_bench" bags/model.json 30 \
            > "$out/$tag.nodeset.$i.log" 2>&1)
    done
done

echo "the main job, then the paper profile's training, each build in turn..." >&2
for tag in base head; do
    (cd "$out/$tag" && timed "$out/$tag.main.log" target/release/reskill launch \
        --train config/train.yaml --evaluate) > "$out/$tag.main"
done
for tag in base head; do
    (cd "$out/$tag" && timed "$out/$tag.paper.log" target/release/reskill train \
        --config config/train-paper.yaml --out "$out/$tag.paper.json" --json) > "$out/$tag.paper"
done

python3 - "$out" "$pairs" << 'EOF' | tee "$out/table.md"
import json, re, statistics, sys
from pathlib import Path
out, pairs = Path(sys.argv[1]), int(sys.argv[2])
tags = ("base", "head")
rev = {t: (out / f"{t}.rev").read_text().strip() for t in tags}
row = lambda what, f: print(f"| {what} | {f('base')} | {f('head')} |")
wall_cpu = lambda t, k: [float(x) for x in (out / f"{t}.{k}").read_text().split()]
print(f"| figure | before ({rev['base']}) | after ({rev['head']}) |")
print("|---|---|---|")
row("clean `cargo build --release --locked` (the main job's), wall / CPU",
    lambda t: "{:.0f} s / {:.0f} s".format(*wall_cpu(t, "build")))
sims = {t: [json.loads((out / f"{t}.sim.{i}.json").read_text())["steps_per_cpu_second"]
            for i in range(1, pairs + 1)] for t in tags}
row(f"`reskill bench sim --episodes 40 --threads 1`, steps per CPU s, median of {pairs}",
    lambda t: f"{statistics.median(sims[t]):,.0f}")
def node_set(t):
    # Control periods are counted by the newer bench only.
    runs = [(out / f"{t}.nodeset.{i}.log").read_text() for i in range(1, pairs + 1)]
    per_min = [float(re.search(r"\((\d+) episodes/min\)", r).group(1)) for r in runs]
    periods = [int(m.group(1)) for r in runs if (m := re.search(r"\((\d+) us each\)", r))]
    text = f"{statistics.median(per_min):.0f} episodes a minute"
    return text + (f", {statistics.median(periods):.0f} us per control period" if periods else "")
row(f"`node_set_bench bags/model.json 30` (each build's own model), median of {pairs}", node_set)
def main(t):
    text = (out / f"{t}.main.log").read_text()
    spans = re.findall(r"(\d+) episodes: ([\d.]+) s through the nodes, ([\d.]+) s in-process", text)
    n = sum(int(a) for a, _, _ in spans)
    nodes = sum(float(b) for _, b, _ in spans)
    inproc = sum(float(c) for _, _, c in spans)
    wall, cpu = wall_cpu(t, "main")
    return (f"{wall:.0f} s ({cpu:.0f} CPU s); {n} episodes {nodes:.0f} s through the nodes, "
            f"{inproc:.1f} s in-process (2 threads): {nodes / inproc:.0f}x")
row("the main job, `reskill launch --train config/train.yaml --evaluate`", main)
def paper(t):
    s = json.loads((out / f"{t}.paper.log").read_text().strip().splitlines()[-1])
    q = s["query_wall_s"]
    wall, cpu = wall_cpu(t, "paper")
    return (f"{wall:.0f} s ({cpu:.0f} CPU s); REPS query mean {statistics.mean(q):.2f} s, "
            f"max {max(q):.2f} s")
row("the paper profile's training, `reskill train --config config/train-paper.yaml`", paper)
EOF
