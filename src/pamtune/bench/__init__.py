"""Tuning on the real bench (thesis 6.8.2, 7.5): server, client, drivers, safety.

* :mod:`pamtune.bench.protocol`: length-prefixed, schema-validated, HMAC-signed JSON frames;
* :mod:`pamtune.bench.server`: fixed-rate control loop + journal + request server
  (``pamtune bench serve``);
* :mod:`pamtune.bench.client`: :class:`~pamtune.bench.client.BenchClient` (Lazy Pirate) and
  :class:`~pamtune.bench.client.BenchEvaluator` (the study's Evaluator protocol);
* :mod:`pamtune.bench.drivers`: BeagleBone PWM, UDP camera stream, ADC, and the virtual bench;
* :mod:`pamtune.bench.virtual`: the simulator's lane physics advanced in real time;
* :mod:`pamtune.bench.safety`: limits and watchdogs;
* :mod:`pamtune.bench.metrics`: recorded trajectory -> the simulator's metric dict.

See ``docs/bench.md``.
"""
from __future__ import annotations

from .metrics import metrics_batch, trajectory_metrics

__all__ = ["trajectory_metrics", "metrics_batch"]
