"""Reader and detector options a lab needs, and hostile values of every ``bondcal target`` option.

Every expected value is derived from the SYNTHETIC curve the test writes, not from the code.
"""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.core.crushing import detect_crushing
from bondcal.experiment import curvegen

# --- a force offset larger than the loading level ------------------------------------------------

@pytest.mark.parametrize("offset", [1.2, 12.0, 40.0])
def test_an_offset_above_the_loading_level_still_counts_travel_from_first_contact(offset):
    """The detector's loading level is 5 noise floors (1 N at 0.2 N of noise): an offset above it
    made the record "loaded" from its first sample, and the travel counted from the record's
    start: 62 um too long on these curves (their approach)."""
    for seed in range(5):
        c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=0.2, clip_at_zero=False)
        cp = detect_crushing(c.displacement_m, c.force_N + offset)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=6e-6)
        assert cp.contact_m == pytest.approx(c.contact_m, abs=6e-6)
        assert cp.load_N == pytest.approx(c.crushing_load_N + offset, abs=1e-9)  # not tared: in the load


def test_a_noise_free_offset_plateau_counts_from_its_first_contact():
    x = np.arange(1000) * 1e-6                             # 1 um a sample
    rise = np.clip(x - 200e-6, 0, None)                    # contact at sample 200
    f = 12.0 + 60.0 * (rise / 450e-6) ** 1.5
    f[651:] = 12.0 + 5.0                                   # crushing at 450 um of travel, sample 650
    cp = detect_crushing(x, f)
    # first contact: 0.05 N above the plateau, where 60 (d / 450 um)^1.5 = 0.05
    d_contact = 450e-6 * (0.05 / 60.0) ** (1 / 1.5)
    first = int(np.ceil((200e-6 + d_contact) / 1e-6 - 1e-9))
    assert cp.contact_index == first
    assert cp.displacement_m == pytest.approx(650e-6 - x[first], abs=1e-12)


def test_a_record_starting_at_a_rising_preload_is_not_taken_for_an_offset():
    """A record that starts at a preload rises at once: its travel counts from its start, as the
    generator zeroes it there (the rule above must not move it)."""
    for seed in range(12):
        c = curvegen.tester_curve(np.random.default_rng(seed), approach_m=0.0, preload_N=1.0, noise_N=0.3,
                                  step_m=0.25e-6)
        cp = detect_crushing(c.displacement_m, c.force_N)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=3e-6)
