"""``make bench``: every benchmark under bench/, printing figures (none is asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_cars  # noqa: E402
import bench_commands  # noqa: E402
import bench_engine  # noqa: E402
import bench_estimation  # noqa: E402
import bench_network  # noqa: E402
import bench_optim  # noqa: E402
import bench_predictors  # noqa: E402
import bench_rk4_step  # noqa: E402
import bench_speedup  # noqa: E402
import bench_sweep  # noqa: E402
import bench_tuning  # noqa: E402

# The guard matters: bench_sweep's process pool and Dask workers are spawned, and a spawned
# process imports this file again as its main module.
if __name__ == "__main__":
    modules = (
        bench_engine,
        bench_cars,
        bench_rk4_step,
        bench_network,
        bench_predictors,
        bench_estimation,
        bench_optim,
        bench_tuning,
        bench_sweep,
        bench_speedup,
        bench_commands,
    )
    for module in modules:
        print(f"\n== {module.__name__} ==")
        module.main()
