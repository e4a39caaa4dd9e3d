"""An example third-party method for cobev's Table 1: trust the most pessimistic agent.

``pessimist`` is registered through this distribution's ``cobev.methods`` entry point
(pyproject.toml), so ``cobev evaluate`` reports it as a row and ``cobev serve`` offers it as a
fusion mode, with no change to cobev. The README says what it does and why.
"""

from __future__ import annotations

import numpy as np

from cobev.pipeline import Decision, PlanInputs
from cobev.planning import FUSION_MODES, channel_bytes, prioritize

__all__ = ["pessimist"]


def pessimist(x: PlanInputs) -> Decision:
    """Per candidate, the lowest score any agent gives it: F_i = min_a min_t C^t_{a,i}.

    Args:
        x: the scenario's inputs; ``x.ego`` and each of ``x.supporters`` hold (N, T) clearances
            ``C`` in metres (higher is safer) of the same N candidates.

    Returns:
        The candidates ranked by F, highest first (equal F by ``x.tie_order``); every supporter
        linked; the bytes of sending each one's N scores (cobev's count for its naive row).
    """
    tables = [x.ego, *x.supporters]
    scores = np.min([t.min_score() for t in tables], axis=0).astype(np.float64)  # Shape: (N,)
    links = tuple(range(len(x.supporters)))
    n = x.ego.num_candidates
    nbytes = channel_bytes(FUSION_MODES["naive"], len(x.supporters), len(links), n)
    return Decision(prioritize(scores, x.tie_order), links, nbytes, scores)


#: Communicators the row assumes: every available supporter (cobev's scenarios have up to 3).
pessimist.n_com = 3
