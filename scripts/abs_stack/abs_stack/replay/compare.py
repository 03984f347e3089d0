"""A re-simulation's answers against the original bag: per topic, by stamp."""

from __future__ import annotations

import dataclasses
import math

from rosbags.highlevel import AnyReader

from abs_stack.replay.bag import messages_by_stamp
from abs_stack.replay.resim_graph import COMPARED_TOPICS


def compare_messages(original: dict[int, object], resim: dict[int, object]) -> dict:
    """Per-field comparison of two {stamp_ns: decoded message} maps of one topic.

    Returns {"compared": stamps on both sides, "missing_in_resim": count, "missing_in_original":
    count, "max_abs_difference": {float field: largest |resim - original| over the common stamps
    (0 for two NaNs, inf for one), None with nothing compared}, "mismatches": {bool or integer
    field: stamps where they differ}}.  The header is the pairing key and not compared.
    """
    common = sorted(original.keys() & resim.keys())
    report = {"compared": len(common),
              "missing_in_resim": len(original.keys() - resim.keys()),
              "missing_in_original": len(resim.keys() - original.keys()),
              "max_abs_difference": {}, "mismatches": {}}
    sample = next(iter(original.values() or resim.values()), None)
    if sample is None:
        return report
    for field in dataclasses.fields(sample):
        value = getattr(sample, field.name)
        if field.name == "header":
            continue
        if isinstance(value, float):
            largest = None if not common else 0.0
            for stamp in common:
                a, b = getattr(original[stamp], field.name), getattr(resim[stamp], field.name)
                if math.isnan(a) and math.isnan(b):
                    continue
                difference = abs(b - a) if not (math.isnan(a) or math.isnan(b)) else math.inf
                largest = max(largest, difference)
            report["max_abs_difference"][field.name] = largest
        elif isinstance(value, (bool, int)):
            report["mismatches"][field.name] = sum(
                getattr(original[s], field.name) != getattr(resim[s], field.name) for s in common)
    return report


def compare_bags(original: AnyReader, resim: AnyReader, topics=COMPARED_TOPICS) -> dict:
    """{topic: compare_messages(...)} of ``topics`` between two opened bags."""
    return {topic: compare_messages(messages_by_stamp(original, topic),
                                    messages_by_stamp(resim, topic)) for topic in topics}


def format_report(topics: dict) -> str:
    """The comparison as a table: one row per compared field."""
    rows = [("topic", "field", "max |diff|", "compared", "missing in resim",
             "missing in original")]
    for topic, result in topics.items():
        fields = [(name, "-" if value is None else f"{value:.3g}")
                  for name, value in result["max_abs_difference"].items()]
        fields += [(name, f"{count} differ") for name, count in result["mismatches"].items()]
        for name, text in fields or [("-", "-")]:
            rows.append((topic, name, text, str(result["compared"]),
                         str(result["missing_in_resim"]), str(result["missing_in_original"])))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip()
                     for row in rows)
