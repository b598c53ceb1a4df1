#!/usr/bin/env python3
"""A 10^5-reading calibration from numpy arrays through the Python bindings, timed.

The data are those of `cargo bench -p kincal --bench solver -- workflow_all_free` (the library's
own time of the same call): a PUMA 560 with every parameter perturbed (the paper's tolerances),
ball-bar lengths at random configurations over the nine pairings, 0.02 mm LVDT noise, all 54
parameters free from design values. They are made by the library, copied out to numpy arrays,
and passed back in as arrays: the timed part is `Readings.from_arrays` plus `calibrate`.

    python bench/python_calibrate.py [N] [REPEAT]      # needs the kincal wheel installed
"""
import statistics
import sys
import time

import kincal

n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 5

model = kincal.Model.builtin("puma560")
fixture = kincal.Fixture.builtin("paper")
sim = kincal.simulate(
    model, fixture, random=n, seed=1, readings_seed=1,
    tolerance={"length_mm": 1.0, "angle_deg": 0.15, "encoder_offset": 0.15, "scale": 5e-4},
    noise={"lvdt_mm": 0.02, "repeatability_deg": 0.0, "backlash_deg": 0.0, "counts_per_deg": 0.0},
)
r = sim.readings
joints, lengths, chuck, sphere = r.joints, r.lengths_mm, r.chuck, r.sphere

convert, convert_cpu, total = [], [], []
for _ in range(repeat):
    t0, c0 = time.perf_counter(), time.process_time()
    readings = kincal.Readings.from_arrays(model, joints, lengths_mm=lengths, chuck=chuck, sphere=sphere)
    t1, c1 = time.perf_counter(), time.process_time()
    convert_cpu.append(c1 - c0)
    report = kincal.calibrate(model, fixture, readings, all_free=True, sigmas={"ballbar_mm": 0.02})
    t2 = time.perf_counter()
    convert.append(t1 - t0)
    total.append(t2 - t0)
    assert report.termination.endswith("Tolerance"), report.termination

ms = lambda v: f"{1e3 * v:.1f} ms"
print(f"{n} readings, {report.iterations} iterations, {repeat} runs")
print(f"Readings.from_arrays: median {ms(statistics.median(convert))} "
      f"(CPU {ms(statistics.median(convert_cpu))})")
print(f"from_arrays + calibrate: median {ms(statistics.median(total))}, "
      f"min {ms(min(total))}, max {ms(max(total))}")
