"""Alignment of the closed loop with the offline simulator (experiments/loop_compare.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmsm_control.experiments.loop_compare import (PREROLL, Segment, assemble_trace, compare,
                                                   first_sample, metric_differences,
                                                   segments, value_at)
from pmsm_control.experiments.scenario import parse_scenarios
from pmsm_control.experiments.simulate import COL
from pmsm_control.model.sim_loop import ROW_FIELDS

DOC = {'defaults': {'control_period': 1e-3, 'duration': 1.6},
       'scenarios': [{'name': 'ls', 'speed_ref': [[0.0, 62.8], [0.3, 30.0]],
                      'load_torque': [[0.0, 0.0], [0.6, 3.0], [1.1, 0.0]]}]}
SC = parse_scenarios(DOC)[0]


def simulator_first_sample(t_b, Ts, n=5000):
    """The rule of experiments/simulate.py's loop, literally: ref_t[j+1] <= t + 1e-6 Ts."""
    for k in range(n):
        if t_b <= k * Ts + 1e-6 * Ts:
            return k


@pytest.mark.parametrize('t_b', [0.3, 0.6, 1.1, 0.7, 0.0005, 0.0015, 1e-3, 0.123456])
def test_first_sample_is_the_simulators(t_b):
    assert first_sample(t_b, 1e-3) == simulator_first_sample(t_b, 1e-3)


def test_segments_cut_at_every_breakpoint_of_either_signal():
    assert segments(SC) == [Segment(0, 300, 62.8, 0.0), Segment(300, 600, 30.0, 0.0),
                            Segment(600, 1100, 30.0, 3.0), Segment(1100, 1600, 30.0, 0.0)]


def rows_for(n, k0=PREROLL, load=None):
    rows = np.zeros((n + k0, len(ROW_FIELDS)))
    rows[:, 0] = np.arange(n + k0)
    rows[:, 1] = rows[:, 0] * 1e-3
    rows[:, 2] = np.linspace(0.0, 60.0, n + k0)            # omega
    rows[:, 8] = [0.0] * k0 + [value_at(SC.load_torque, k, 1e-3) for k in range(n)] \
        if load is None else load
    return rows


def answers(rows, seq=None, d1=None):
    """The controller's (seq, omega, d1_hat) for every row: d1_hat = 1000 + k."""
    k = rows[:, 0]
    return (k if seq is None else seq, rows[:, 2], 1000.0 + k if d1 is None else d1)


def test_trace_starts_after_the_preroll_and_aligns_d1_hat():
    rows = rows_for(SC.steps)
    trace, notes = assemble_trace(rows[::-1].copy(), answers(rows), SC)   # any order
    assert notes == [] and len(trace) == SC.steps
    assert trace[0, COL['t']] == 0.0 and trace[0, COL['speed']] == rows[PREROLL, 2]
    assert trace[0, COL['d1_hat']] == 1000 + PREROLL           # the answer to sample k0
    assert trace[300, COL['speed_ref']] == 30.0 and trace[299, COL['speed_ref']] == 62.8
    assert trace[-1, COL['t']] == pytest.approx(1.599)


def test_missing_rows_mismatched_d1_hat_and_load_slips_are_noted():
    rows = rows_for(SC.steps)
    rows[PREROLL + 600, 8] = 0.0                                # load one sample late
    rows = np.delete(rows, [10, 11], axis=0)                   # two samples lost
    none = np.zeros(0)                                         # the controller answered none
    trace, notes = assemble_trace(rows, (none, none, none), SC)
    text = ' | '.join(notes)
    assert '2 of 1600 samples missing' in text
    assert 'd1_hat left empty' in text and np.all(np.isnan(trace[:, COL['d1_hat']]))
    assert 'load torque differs from the schedule in 1 samples' in text


def test_duplicate_rows_count_once():
    rows = rows_for(SC.steps)
    trace, notes = assemble_trace(np.concatenate([rows, rows[:50]]), answers(rows), SC)
    assert len(trace) == SC.steps and notes == []


def test_answers_match_by_seq_whole_counter_turns_apart():
    """The bridge unwraps from the first counter it hears: seq = k - m 256. Answers
    that miss samples leave NaN there (noted); a law without observer (d1_hat NaN in
    every answer) is no missing answer."""
    rows = rows_for(SC.steps)
    rows[:, 2] = np.sin(rows[:, 0] / 37.0)                     # speeds that tell turns apart
    k = rows[:, 0]
    keep = (k % 97) != 5                                       # some samples never answered
    seq = k[keep] - 3 * 256
    trace, notes = assemble_trace(rows, (seq, rows[keep, 2], 1000.0 + k[keep]), SC)
    d1 = trace[:, COL['d1_hat']]
    sk = np.arange(SC.steps) + PREROLL                         # motor_sim's k of each row
    assert np.array_equal(np.isnan(d1), (sk % 97) == 5)
    assert np.array_equal(d1[~np.isnan(d1)], 1000.0 + sk[(sk % 97) != 5])
    missed = int(np.count_nonzero((sk % 97) == 5))
    assert notes == [f'{missed} of {SC.steps} samples without an answer of the controller '
                     '(d1_hat NaN there)']
    trace, notes = assemble_trace(rows, answers(rows, d1=np.full(len(rows), np.nan)), SC)
    assert notes == [] and np.all(np.isnan(trace[:, COL['d1_hat']]))


def test_compare_and_metric_differences():
    rows = rows_for(SC.steps)
    a, _ = assemble_trace(rows, answers(rows), SC)
    b = a.copy()
    b[:, COL['speed']] += 0.01
    c = compare(a, b)
    assert c['speed_rms'] == pytest.approx(0.01) and c['speed_max_abs'] == pytest.approx(0.01)
    assert c['speed_rms_rpm'] == pytest.approx(0.01 * 60 / (2 * math.pi))
    d = metric_differences({'overshoot_rpm': 3.0, 'response_time_s': None},
                           {'overshoot_rpm': 1.0, 'response_time_s': 0.2})
    assert d['overshoot_rpm'] == 2.0 and d['response_time_s'] is None
