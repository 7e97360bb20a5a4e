"""The ``disagreement`` selector: the paper's rule on the replicas' pessimistic predictions."""

from __future__ import annotations

import numpy as np
import pytest

from rodforesight.core.policy import select_chunk
from rodforesight.policies.selectors import DisagreementSelector, DisagreementSelectorOptions


def _members(tilts: np.ndarray) -> np.ndarray:
    """Members [M, k, H + 1, 5] whose tilt about one axis after every action is ``tilts[m, i]``."""
    m, k = tilts.shape
    g = np.zeros((m, k, 17, 5))
    g[..., 3] = tilts[:, :, None]
    return g


def test_a_candidate_the_replicas_disagree_on_loses_to_a_slightly_worse_agreed_one():
    tilts = np.array([[0.1, 0.40, 1.0], [1.3, 0.45, 1.0], [0.1, 0.42, 1.0]])  # cand 0: mean 0.5, spread 0.57
    members = _members(tilts)
    mean = members.mean(0)
    assert DisagreementSelector(kappa=0.0).select(mean, np.zeros((3, 16, 6)), 4, members=members) == 1
    tilts[1, 0] = 0.1  # now all members agree candidate 0 is best
    members = _members(tilts)
    assert DisagreementSelector(kappa=1.0).select(members.mean(0), np.zeros((3, 16, 6)), 4, members=members) == 0
    tilts[1, 0] = 1.3
    members = _members(tilts)
    # mean of cand 0 is 0.5 > 0.423 of cand 1 already; make cand 0's mean best but its spread large
    tilts = np.array([[0.0, 0.40], [0.6, 0.40], [0.0, 0.40]])
    members = _members(tilts)
    sel = DisagreementSelector(kappa=1.0)
    assert DisagreementSelector(kappa=0.0).select(members.mean(0), None, 4, members=members) == 0
    assert sel.select(members.mean(0), None, 4, members=members) == 1


def test_without_members_it_is_the_paper_rule():
    g = _members(np.array([[0.3, 0.1, 0.2]]))[0]
    assert DisagreementSelector().select(g, None, 4) == 1


def test_options_are_validated():
    with pytest.raises(ValueError, match="kappa=-1 must be >= 0"):
        DisagreementSelectorOptions(kappa=-1)


def _predicted(tilt_deg, radial_mm) -> np.ndarray:
    """Predictions [k, H + 1, 5] with these tilts (about one axis) and radial errors after every action."""
    g = np.zeros((len(tilt_deg), 17, 5))
    g[..., 3] = np.asarray(tilt_deg, dtype=float)[:, None]
    g[..., 0] = np.asarray(radial_mm, dtype=float)[:, None]
    return g


def test_margin_keeps_the_first_proposal_unless_another_wins_clearly():
    from rodforesight.policies.selectors import MarginSelector

    sel = MarginSelector(tilt_margin_deg=0.3, radial_margin_mm=0.2)
    close = _predicted([1.0, 0.8, 0.9], [0.3, 0.3, 0.3])  # the paper's rule takes 1, by 0.2° only
    assert select_chunk(close, 4) == 1
    assert sel.select(close, None, 4) == 0
    clear = _predicted([1.0, 0.6, 0.9], [0.3, 0.3, 0.3])  # 0.4° better: beyond the margin
    assert sel.select(clear, None, 4) == 1
    radial = _predicted([1.0, 1.0, 1.0 + 1e-6], [0.5, 0.2, 0.1])  # same tilt, 0.3 mm better radial
    assert select_chunk(radial, 4) == 1 and sel.select(radial, None, 4) == 1
    worse_tilt = _predicted([1.0, 1.1, 1.2], [0.5, 0.1, 0.1])  # better radial but worse tilt: keep 0
    assert sel.select(worse_tilt, None, 4) == 0
    assert MarginSelector(0.0, 0.0).select(close, None, 4) == select_chunk(close, 4)


def test_margin_options_are_validated():
    from rodforesight.policies.selectors import MarginSelectorOptions

    with pytest.raises(ValueError, match="tilt_margin_deg=-0.1 must be >= 0"):
        MarginSelectorOptions(tilt_margin_deg=-0.1)
