#!/usr/bin/env python3
"""The graph split across two hosts: steps/s and per-step time across a veth link (UDP) against
one host with the default transport and one host forced to UDP, in one invocation, alternating.

    . scripts/env.sh
    python scripts/bench_two_hosts.py [--scenario dry] [--repeats 5] [--out bench_results/two_hosts]

Each repeat runs, in turn:

1. ``one host``: ``run_stack.sh SCENARIO`` as shipped (Fast DDS's default transports: shared
   memory between the processes, UDP on loopback for discovery);
2. ``one host, UDP``: the same with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (every sample over
   loopback UDP);
3. ``two hosts (veth), UDP``: the vehicle side (``--only plant,recorder``) in one network
   namespace and the ABS side (``--only estimator,mapping,controller``) in another, joined by a
   veth pair (:mod:`abs_stack.veth`), both ``--discovery subnet`` and UDP-only; the two
   namespaces stand for two machines on one Ethernet segment, without the wire's own latency.

steps/s is the plant's stepping rate (steps / stepping wall time); ms/step its inverse, the
lockstep round trip of one sample: four hops, two of which (wheel_state out, brake_command back)
cross the link in the split graph.  Needs root for the namespaces; without, the third column is
left out and the table says why.  All runs use one leased ROS_DOMAIN_ID.  Writes
OUT/results.json and OUT.md (beside OUT: bench_results/two_hosts.md is committed) and prints the
table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from abs_stack import veth
from abs_stack.bench.common import (DomainScope, machine_line, machine_summary, markdown_table,
                                    number, repository, run_graph)

ONE_HOST, ONE_HOST_UDP, VETH = "one host", "one host, UDP", "two hosts (veth), UDP"
UDP_ONLY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
#: Wall time a split run may take before it counts as failed, s.
RUN_TIMEOUT_S = 300.0


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="dry", help="shipped scenario (default dry)")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each setup (default 5)")
    parser.add_argument("--out", type=Path, default=None,
                        help="results folder (default bench_results/two_hosts)")
    return parser.parse_args(argv)


def stepping(summary: dict) -> dict:
    """steps/s and ms/step of one run from its summary.json."""
    steps, wall_s = summary["steps"], summary["wall_s"]  # wall_s: the plant's stepping time
    return {"steps": steps, "stepping_wall_s": wall_s, "steps_per_s": steps / wall_s,
            "ms_per_step": 1000.0 * wall_s / steps}


def one_host_run(scenario: str, out: Path, extra_env: dict) -> dict:
    saved = {name: os.environ.get(name) for name in extra_env}
    os.environ.update(extra_env)
    try:
        return stepping(run_graph(scenario, out, {}))
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def split_run(scenario: str, out: Path, link: veth.VethLink) -> dict:
    """The two sides in their namespaces at once; the vehicle side's summary."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    run_stack = str(repository() / "scripts" / "run_stack.sh")
    env = {**os.environ, **UDP_ONLY}
    sides = {}
    for side, namespace, nodes in (("vehicle", link.vehicle_ns, "plant,recorder"),
                                   ("abs", link.abs_ns, "estimator,mapping,controller")):
        argv = link.exec_argv(namespace, [run_stack, scenario, "--only", nodes, "--discovery",
                                          "subnet", "--out", str(out / side), "--no-plots"])
        log = open(out / f"{side}.log", "w")
        sides[side] = (subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                        start_new_session=True), log)
    try:
        deadline = time.monotonic() + RUN_TIMEOUT_S
        for side, (process, _) in sides.items():
            code = process.wait(max(1.0, deadline - time.monotonic()))
            if code != 0:
                raise RuntimeError(f"the {side} side exited with {code}: see {out / side}.log")
    finally:
        for process, log in sides.values():
            if process.poll() is None:
                os.killpg(process.pid, 9)
                process.wait()
            log.close()
    return stepping(json.loads((out / "vehicle" / "summary.json").read_text()))


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    out = (args.out or repository() / "bench_results" / "two_hosts").resolve()
    machine = machine_summary()
    missing = veth.unavailable()
    setups = [ONE_HOST, ONE_HOST_UDP] + ([] if missing else [VETH])
    runs = {setup: [] for setup in setups}
    with DomainScope() as domain:
        link_context = veth.veth_link(domain % 250) if not missing else None
        link = link_context.__enter__() if link_context else None
        try:
            for repeat in range(args.repeats):
                for setup in setups:  # alternating, so a drift of the machine hits all alike
                    folder = out / f"run{repeat}-{setup.replace(' ', '_').replace(',', '')}"
                    if setup == ONE_HOST:
                        result = one_host_run(args.scenario, folder, {})
                    elif setup == ONE_HOST_UDP:
                        result = one_host_run(args.scenario, folder, UDP_ONLY)
                    else:
                        result = split_run(args.scenario, folder, link)
                    runs[setup].append(result)
                    print(f"{setup}, run {repeat}: {result['steps_per_s']:.0f} steps/s",
                          flush=True)
        finally:
            if link_context:
                link_context.__exit__(None, None, None)
    medians = {setup: statistics.median(r["steps_per_s"] for r in results)
               for setup, results in runs.items()}
    base = medians[ONE_HOST]
    rows = [[setup, number(medians[setup], ".0f"),
             number(1000.0 / medians[setup], ".3f"),
             number(medians[setup] / base, ".2f"),
             " / ".join(f"{r['steps_per_s']:.0f}" for r in runs[setup])]
            for setup in setups]
    table = markdown_table(["setup", "steps/s (median)", "ms/step", "÷ one host", "runs"], rows)
    text = [f"Measured {machine_line(machine)}; scenario {args.scenario}, {args.repeats} runs "
            "of each setup, alternating (`python scripts/bench_two_hosts.py`).", "", table, ""]
    if missing:
        text.append(f"Two hosts not measured: {missing}.")
    else:
        udp_us = 1e3 * (1000.0 / medians[ONE_HOST_UDP] - 1000.0 / base)
        veth_us = 1e3 * (1000.0 / medians[VETH] - 1000.0 / medians[ONE_HOST_UDP])
        spread = max(max(r["ms_per_step"] for r in rs) - min(r["ms_per_step"] for r in rs)
                     for rs in runs.values())
        text.append(f"Median step: UDP instead of shared memory {udp_us:+.0f} µs, the veth "
                    f"between two network stacks {veth_us:+.0f} µs more (two of the step's four "
                    f"hops cross it), against a run-to-run spread of up to {1e3 * spread:.0f} µs "
                    "within one setup. A step's time is the four nodes' processing "
                    "(docs/performance.md), not the transport; a real link adds its round-trip "
                    "time to every step.")
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"machine": machine, "scenario": args.scenario,
                                                  "runs": runs, "medians": medians}, indent=2))
    out.with_suffix(".md").write_text("\n".join(text) + "\n")
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
