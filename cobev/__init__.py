"""cobev: cooperative BEV forecasting, scoring and planning (see README.md).

Importing the package sets ``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets it: torch's
OpenMP workers (libgomp) then sleep between parallel regions instead of spinning. cobev loads
torch lazily, after this, so the runtime reads the policy when it starts. On a machine whose
cores are shared (the dashboard's server beside the browser, tests, other jobs), spinning
workers steal the cores the other threads need and wait on threads that are descheduled: the
forecaster's pass on a drag's four agents took 330-560 ms median at load 2-4 with the default
policy and 66-140 ms with this one, its outputs bit for bit the same (the same threads split
the same work; only how an idle thread waits changes). A process that imported torch first
keeps the policy it started with.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
