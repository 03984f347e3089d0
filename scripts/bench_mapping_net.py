"""Time one evaluation of the shipped mapping net (microseconds per call, median of many).

    python3 scripts/bench_mapping_net.py [--calls N] [--repeats R]

Prints the median over R repeats of N calls each, for the bare net (normalised inputs) and for
the full SlipMap.evaluate the node calls every period (clamping + normalisation + net).  The
budget is 50 us a call (issue 5); no assertion: this is a measurement, run it on a quiet machine.
"""

import argparse
import statistics
import sys
import timeit

from abs_mapping.mapping_net import SlipMap, shipped_weights_path
from abs_mapping.mlp import TwoInputEvaluator


def microseconds_per_call(function, calls: int, repeats: int) -> float:
    timings = timeit.repeat(function, number=calls, repeat=repeats)
    return statistics.median(timings) / calls * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per repeat")
    parser.add_argument("--repeats", type=int, default=15, help="repeats (the median is shown)")
    args = parser.parse_args(argv)
    slip_map = SlipMap.load(shipped_weights_path())
    net = TwoInputEvaluator(slip_map.net)
    # Inputs that vary, including clamped ones, so no branch is favoured.
    inputs = [(0.425, 120.0), (8.0, 40.0), (1.667, 133.33), (0.2, 0.0), (4.0, 75.5)]
    state = {"i": 0}

    def evaluate_mapping():
        theta, omega = inputs[state["i"] % 5]
        state["i"] += 1
        return slip_map.evaluate(theta, omega)

    def evaluate_net():
        return net(0.3, -0.2)

    print(f"mapping net {slip_map.net.layer_sizes}, weights {shipped_weights_path()}")
    net_us = microseconds_per_call(evaluate_net, args.calls, args.repeats)
    print(f"net only (normalised inputs):      {net_us:6.2f} us/call")
    mapping_us = microseconds_per_call(evaluate_mapping, args.calls, args.repeats)
    print(f"SlipMap.evaluate (clamp + net):    {mapping_us:6.2f} us/call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
