"""``depal bench``: per-stage latency and memory of the pipeline on synthetic (or dataset)
scenes, with recording off / disabled / on, size and item-count sweeps, and an Open3D-only peer
baseline scored on the same captures.

Modules: ``scenes`` (what to run), ``timing`` (repeated runs, statistics, memory), ``peer`` (the
baseline), ``memprobe`` (peak RSS of one run in a fresh process), ``runner`` (the whole
benchmark), ``report`` (text and JSON).
"""
