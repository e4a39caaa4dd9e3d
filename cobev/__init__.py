"""cobev: cooperative BEV forecasting, scoring and planning (see README.md).

Importing the package sets ``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets it: torch's
OpenMP workers (libgomp) then sleep at a barrier instead of spinning. cobev loads torch lazily,
after this, so the runtime reads the policy when it starts; a process that imported torch first
keeps the policy it started with. Why: the dashboard runs its forecaster on cores it shares
(the browser's software rendering beside the server, other jobs), and a thread spinning at a
barrier while its partner is descheduled burns the slice the partner needs. The outputs are
bit for bit the same (the same threads split the same work; only how an idle one waits
changes). Paired runs here at load 2-4: the forecaster's pass on a drag's four agents 330-560
ms median with the default policy, 66-140 ms with this one; later pairs at load 3-7 showed no
difference either way (benchmarks/bench_app.py --only drag records the policy it ran with).
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
