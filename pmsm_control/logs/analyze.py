"""analyze: the offline simulator's metrics, plots and CSV traces, from recorded logs.

    analyze LOG [LOG2 ...] [--json OUT] [--plots DIR] [--csv DIR] [--sample-period TS]
            [--motor FILE] [--status-band RPM] [--status-band-rel FRACTION]

LOG is a bag directory (``mcap_recorder`` or ``ros2 bag record -s mcap``) or one
``.mcap`` file. The trace is rebuilt on the time base of ``/speed`` (or, without it,
the omega of ``/drive/state``), times are log (receive) times:

- ``speed_ref``, ``load_torque``, ``i_q``, ``i_d``, ``d1_hat``, ``u_d``, ``u_q``: the
  last message at or before each speed sample (zero-order hold: a setpoint holds
  until the next one); ``i_q``/``i_d`` from ``/iq``/``/id`` or else ``/drive/state``,
  ``u_d``/``u_q`` from ``/drive/command``;
- the trace starts at the first ``/speed_ref`` message (the commanded setpoint is
  unknown before it); ``load_torque`` is 0 before its first message, so publish the
  initial load before the setpoint for a run that starts loaded;
- the drive's sample clock instead of log times: sample k of ``/drive/state`` is at
  (seq_k - seq_0) TS, and the speed is that sample's omega (by seq, not by log time:
  a recorder behind a lockstep loop does not keep log times in order across topics),
  i_d and i_q that sample's currents, u_d and u_q the command answering it (by its
  seq); every other message is put between the two samples around its log time (so
  a setpoint published while the simulator holds before sample k acts from sample
  k, as offline). A lockstep run advances simulated time by TS per answered sample,
  however long the wall clock took. Used
  - by itself on a log of the simulated time: one that holds motor_sim's lockstep
    ``/clock`` (closed_loop records it), whose values advance in equal steps, one
    per sample; TS is that step (``sim_sample_period``). Such a log's times are the
    simulated time of each message's publication (docs/mcap.md);
  - with ``--sample-period TS`` on a lockstep log recorded on the wall clock (older
    runs, a recorder without /clock), or to override the step read from /clock.
- metrics: ``pmsm_control.experiments.metrics.compute_metrics`` (the one metrics
  module, events found from the signals), so a log and a simulation of the same
  scenario are compared with the same definitions; and ``ripple_metrics`` (steady
  speed ripple, i_q ripple, u_q chatter, current RMS) of the measured signals.
- run status: ``pmsm_control.experiments.metrics.run_status`` on the recorded speed,
  currents and voltage commands (``log_status``), against the ``limits:`` (i_max,
  i_trip, V_dc) of ``--motor FILE`` (default: the package's config/motor.yaml, as
  for ``experiment``); ``--status-band`` / ``--status-band-rel`` widen the status
  band for a noisy drive (defaults 10 r/min, 2 %). A signal the log lacks is left
  out of the checks; the samples before a recorded signal's first message (NaN in
  the trace) are not judged. The table shows a failed log's status instead of its
  metrics; the JSON has ``status`` and ``reason`` per log.

A log of ``speed_controller/observed`` (the controller's batches of every sample it
answered, nodes/observed.py; what closed_loop records in real time) instead of the
per-sample topics: its rows stand for whichever of /speed, /iq, /id, /d1_hat,
/drive/state and /drive/command the log lacks, each row at the controller's stamp
of its sample, and by seq where the drive's sample clock is used.

Bad input (missing file, not MCAP, no /speed_ref or no speed) prints one
``error: ...`` line and exits 2; a truncated file is read up to its last complete
chunk with a ``warning: ...`` line.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pmsm_control.config_errors import ArgumentParser, ConfigError, check_number, exit_on_config_error
from pmsm_control.drive_interface import C, COMMAND_LABEL, COMMAND_TOPIC, S, STATE_LABEL, \
    STATE_TOPIC
from pmsm_control.logs.series import F64, Log, Series, read_log, table_rows
from pmsm_control.units import RPM_PER_RAD_S

# The nodes' names are relative; a log of nodes in the root namespace has them so:
STATE_TOPIC, COMMAND_TOPIC = '/' + STATE_TOPIC, '/' + COMMAND_TOPIC
CLOCK_TOPIC = '/clock'   # absolute by convention, in every namespace
OBSERVED_TOPIC = '/speed_controller/observed'
NEEDED = ('/speed', '/speed_ref', '/load_torque', '/iq', '/id', '/d1_hat', STATE_TOPIC,
          COMMAND_TOPIC, CLOCK_TOPIC, OBSERVED_TOPIC)


def _zoh(t_ns: np.ndarray, values: np.ndarray, base_ns: np.ndarray, before=np.nan):
    """Values held from each message until the next, sampled at ``base_ns``."""
    idx = np.searchsorted(t_ns, base_ns, side='right') - 1
    out = np.where(idx >= 0, values[np.clip(idx, 0, None)], before)
    return out.astype(float)


def _array_column(log: Log, topic: str, label: str, index: int):
    s = log.series.get(topic)
    if s is None or s.count == 0 or not isinstance(s.values, np.ndarray) or s.values.ndim != 2:
        return None
    if s.label != label:
        raise ConfigError(f'{log.path}: {topic}', f'layout label {s.label!r}, expected '
                          f'{label!r} (drive_interface.py)')
    return s.t_ns, s.values[:, index]


def observed_as_topics(log: Log) -> list[str]:
    """Put the rows of speed_controller/observed in place of the per-sample topics the
    log lacks (module docstring); the topics so made. One row per seq (a sample
    answered twice: its first answer, as for /drive/command), in seq order."""
    from pmsm_control.drive_interface import COMMAND_FIELDS, STATE_FIELDS
    from pmsm_control.nodes.observed import OBSERVED_FIELDS

    s = log.series.get(OBSERVED_TOPIC)
    if s is None or s.count == 0:
        return []
    try:
        rows = table_rows(s, OBSERVED_FIELDS)
    except ValueError as exc:
        raise ConfigError(log.path, str(exc)) from None
    o = {f: i for i, f in enumerate(OBSERVED_FIELDS)}
    rows = rows[np.argsort(rows[:, o['seq']], kind='stable')]
    seq = rows[:, o['seq']]
    rows = rows[np.r_[True, seq[1:] != seq[:-1]]]
    t_ns = np.round(rows[:, o['stamp']] * 1e9).astype(np.int64)
    made = []

    def put(topic: str, series: Series) -> None:
        if topic not in log.series or log.series[topic].count == 0:
            log.series[topic] = series
            made.append(topic)
    for topic, field in (('/speed', 'omega'), ('/iq', 'i_q'), ('/id', 'i_d'),
                         ('/d1_hat', 'd1_hat')):
        put(topic, Series(topic, F64, t_ns, rows[:, o[field]].copy()))

    def table(fields, label, values):
        out = np.full((len(rows), len(fields)), np.nan)
        for f, v in values.items():
            out[:, fields.index(f)] = v
        return Series('', 'std_msgs/msg/Float64MultiArray', t_ns, out, label)
    col = {f: rows[:, o[f]] for f in OBSERVED_FIELDS}
    put(STATE_TOPIC, table(STATE_FIELDS, STATE_LABEL, {f: col[f] for f in (
        'seq', 'stamp', 'omega', 'i_d', 'i_q')}))
    put(COMMAND_TOPIC, table(COMMAND_FIELDS, COMMAND_LABEL, {f: col[f] for f in (
        'seq', 'stamp', 'u_d', 'u_q')}))
    return made


def _scalar(log: Log, topic: str):
    s = log.series.get(topic)
    if s is None or s.count == 0 or not isinstance(s.values, np.ndarray) or s.values.ndim != 1:
        return None
    return s.t_ns, s.values


def sample_clock(log: Log, sample_period: float):
    """Map log times [ns] onto the drive's sample clock [ns] (see ``--sample-period``)."""
    state = _array_column(log, STATE_TOPIC, STATE_LABEL, S['seq'])
    if state is None:
        raise ConfigError(f'{log.path}: {STATE_TOPIC}',
                          '--sample-period needs the drive samples in the log')
    log_ns, seq = state
    first = np.r_[True, seq[1:] > np.maximum.accumulate(seq)[:-1]]  # resends: first copy
    log_ns, seq = log_ns[first], seq[first]
    clock_ns = (seq - seq[0]) * (sample_period * 1e9)

    def remap(src, snap: bool = False):
        if src is None:
            return None
        t_ns, values = src
        if snap:
            k = np.clip(np.searchsorted(log_ns, t_ns, side='right') - 1, 0, None)
            return clock_ns[k], values
        return np.interp(t_ns, log_ns, clock_ns), values

    def state_column(index: int):
        """A /drive/state column on the sample clock itself (by seq, not log time)."""
        return clock_ns, _array_column(log, STATE_TOPIC, STATE_LABEL, index)[1][first]
    def by_seq(topic: str, label: str, index: int):
        """A column of a topic whose messages carry the sample's seq (/drive/command
        answers sample seq: its voltage acts from that sample), on the sample clock."""
        src = _array_column(log, topic, label, 0)
        if src is None:
            return None
        s = src[1]
        keep = np.r_[True, s[1:] > np.maximum.accumulate(s)[:-1]]   # first answer of each
        return (s[keep] - seq[0]) * (sample_period * 1e9), \
            _array_column(log, topic, label, index)[1][keep]
    remap.state_column = state_column
    remap.by_seq = by_seq
    return remap


def sim_sample_period(log: Log) -> float | None:
    """TS [s] of a log of lockstep simulated time, else None.

    motor_sim publishes /clock once per sample, t = k Ts: the recorded values (the
    message contents, not their log times) then advance in one equal step. A clock
    that advances unevenly (``replay --clock``: the played log time, 40 times a wall
    second) is no sample clock; nor is one without the drive's samples in the log.
    """
    s = log.series.get(CLOCK_TOPIC)
    if s is None or s.count < 3 or STATE_TOPIC not in log.series:
        return None
    try:
        t = np.array([v.clock.sec * 1_000_000_000 + v.clock.nanosec for v in s.values],
                     dtype=np.int64)
    except AttributeError:
        return None
    steps = np.diff(np.unique(t))
    if len(steps) < 2 or steps[0] <= 0 or not np.all(steps == steps[0]):
        return None
    return int(steps[0]) * 1e-9


def trace_from_log(log: Log, sample_period: float | None = None) -> dict[str, np.ndarray]:
    """The trace columns (simulate.TRACE_COLUMNS; NaN where the log lacks a topic).

    ``sample_period``: put the trace on the drive's sample clock (``--sample-period``).
    """
    def remap(src, snap=False):
        return src
    if sample_period is not None:
        remap = sample_clock(log, sample_period)
    if sample_period is not None:
        # The drive's own samples carry seq: exact on the sample clock. /speed (the same
        # omega, from the controller) is only placed by its log time, and a recorder
        # behind a lockstep loop does not keep log times in order across topics.
        speed = remap.state_column(S['omega'])
    else:
        speed = _scalar(log, '/speed') or _array_column(log, STATE_TOPIC, STATE_LABEL, S['omega'])
    if speed is None:
        raise ConfigError(log.path, 'no speed in the log (needs /speed or /drive/state); '
                          f'topics: {sorted(log.counts) or "none"}')
    ref = remap(_scalar(log, '/speed_ref'))
    if ref is None:
        raise ConfigError(log.path, 'no /speed_ref messages (std_msgs/Float64) in the log; '
                          f'topics: {sorted(log.counts) or "none"}')
    # From the first setpoint on; of samples with the same log time keep the last
    # (the metrics need strictly increasing time).
    keep = (speed[0] >= ref[0][0]) & np.r_[np.diff(speed[0]) > 0, True]
    base = speed[0][keep]
    if len(base) < 2:
        raise ConfigError(log.path, 'fewer than 2 speed samples after the first /speed_ref')
    cols = {'t': (base - ref[0][0]) * 1e-9,
            'speed_ref': _zoh(*ref, base),
            'speed': speed[1][keep].astype(float)}
    load = remap(_scalar(log, '/load_torque'))
    cols['load_torque'] = _zoh(*load, base, before=0.0) if load else np.zeros(len(base))
    sources = {
        'i_q': _scalar(log, '/iq') or _array_column(log, STATE_TOPIC, STATE_LABEL, S['i_q']),
        'i_d': _scalar(log, '/id') or _array_column(log, STATE_TOPIC, STATE_LABEL, S['i_d']),
        'd1_hat': _scalar(log, '/d1_hat'),
        'u_d': _array_column(log, COMMAND_TOPIC, COMMAND_LABEL, C['u_d']),
        'u_q': _array_column(log, COMMAND_TOPIC, COMMAND_LABEL, C['u_q']),
    }
    exact = {}
    if sample_period is not None:
        # On the sample clock the drive's own columns go by seq, as the speed does: the
        # currents it measured at sample k, the command answering sample k. (The
        # controller's /iq, /id are placed by log time only.)
        exact = {'i_q': remap.state_column(S['i_q']), 'i_d': remap.state_column(S['i_d']),
                 'u_d': remap.by_seq(COMMAND_TOPIC, COMMAND_LABEL, C['u_d']),
                 'u_q': remap.by_seq(COMMAND_TOPIC, COMMAND_LABEL, C['u_q'])}
    for name, src in sources.items():
        src = exact.get(name) or remap(src)
        cols[name] = _zoh(*src, base) if src else np.full(len(base), np.nan)
    return cols


def log_status(trace: dict[str, np.ndarray], limits, **options):
    """``metrics.run_status`` of a log's trace against ``limits`` (DriveLimits).

    Columns the log has no source for (all NaN) are left out; the samples before
    the last of the recorded columns starts (NaN before its first message) are not
    judged. ``options``: run_status's keyword arguments (status band, ...).
    """
    from pmsm_control.experiments.metrics import limit_kwargs, run_status

    cols = {c: trace[c] for c in ('i_d', 'i_q', 'u_d', 'u_q')}
    cols = {c: (None if np.all(np.isnan(x)) else x) for c, x in cols.items()}
    start = max([int(np.argmax(~np.isnan(x))) for x in cols.values() if x is not None],
                default=0)
    start = min(start, len(trace['t']) - 2)
    cut = {c: None if x is None else x[start:] for c, x in cols.items()}
    return run_status(trace['t'][start:], trace['speed_ref'][start:], trace['speed'][start:],
                      trace['load_torque'][start:], cut['i_d'], cut['i_q'], cut['u_d'],
                      cut['u_q'], **limit_kwargs(limits), **options)


def analyze_log(path: str, sample_period: float | None = None, limits=None,
                status_options: dict | None = None, namespace: str = '') -> dict:
    """Read one log; return {'path', 'trace', 'metrics', 'status', 'counts', ...}.

    ``limits``: the drive's DriveLimits for the run status (default: DriveLimits()).
    ``namespace``: the axis whose topics to read (``/axis0``: /axis0/speed, ...).
    """
    from pmsm_control.experiments.metrics import compute_metrics, ripple_metrics
    from pmsm_control.model.params import DriveLimits

    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    log = read_log(path, topics=[t if t == CLOCK_TOPIC else ns + t for t in NEEDED])
    if ns:         # the axis's names as the root namespace's
        log.series = {t[len(ns):] if t.startswith(ns + '/') else t: s
                      for t, s in log.series.items()}
    from_observed = observed_as_topics(log)
    if sample_period is not None:
        time_base = {'kind': 'sample_clock', 'sample_period': sample_period,
                     'from': '--sample-period'}
    elif (sample_period := sim_sample_period(log)) is not None:
        time_base = {'kind': 'sample_clock', 'sample_period': sample_period,
                     'from': CLOCK_TOPIC}
    else:
        time_base = {'kind': 'log_time'}
    trace = trace_from_log(log, sample_period)
    try:
        metrics = compute_metrics(trace['t'], trace['speed_ref'], trace['speed'],
                                  trace['load_torque'])
        ripple = ripple_metrics(trace['t'], trace['speed_ref'], trace['speed'],
                                trace['load_torque'], trace['i_d'], trace['i_q'], trace['u_q'])
        status = log_status(trace, limits or DriveLimits(), **(status_options or {}))
    except ValueError as exc:
        raise ConfigError(str(path), f'cannot compute the metrics ({exc})') from None
    return {'path': str(path), 'trace': trace, 'metrics': metrics, 'ripple': ripple,
            'status': status, 'counts': log.counts, 'duration_s': float(trace['t'][-1]),
            'time_base': time_base, 'from_observed': from_observed,
            'warnings': log.warnings, 'files': log.files}


def _names(paths: list[str]) -> list[str]:
    names = []
    for p in paths:
        base = Path(p.rstrip('/')).name
        base = base[:-5] if base.endswith('.mcap') else base
        name, i = base, 2
        while name in names:
            name, i = f'{base}_{i}', i + 1
        names.append(name)
    return names


def _time_base_label(tb: dict) -> str:
    if tb['kind'] == 'log_time':
        return 'log times'
    return f"seq x {tb['sample_period']:g} s ({tb['from']})"


def format_table(names: list[str], results: list[dict]) -> str:
    from pmsm_control.experiments.metrics import METRIC_KEYS, RIPPLE_KEYS
    from pmsm_control.experiments.report import fmt_value

    rows = [['metric', *names], ['status', *[r['status'].label for r in results]]]
    for key in METRIC_KEYS:   # a failed log: its status, not its numbers
        rows.append([key, *['' if not r['status'].ok else fmt_value(key, r['metrics'][key])
                            for r in results]])
    for key in RIPPLE_KEYS:
        rows.append([key, *['' if not r['status'].ok else fmt_value(key, r['ripple'][key])
                            for r in results]])
    rows.append(['duration_s', *[f"{r['duration_s']:.3f}" for r in results]])
    rows.append(['speed_samples', *[str(len(r['trace']['t'])) for r in results]])
    rows.append(['time_base', *[_time_base_label(r['time_base']) for r in results]])
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ['  '.join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(row, widths))) for row in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    failed = [f'  {n}: {r["status"].label}: {r["status"].reason}'
              for n, r in zip(names, results) if not r['status'].ok]
    if failed:
        lines += ['', 'Failed logs (status: reason; rules in docs/experiments.md):', *failed]
    lines.append(f'{len(failed)} of {len(results)} logs failed')
    return '\n'.join(lines)


def write_csv(path: Path, trace: dict) -> None:
    from pmsm_control.experiments.report import write_csv as write_rows
    from pmsm_control.experiments.simulate import TRACE_COLUMNS
    write_rows(path, TRACE_COLUMNS, np.column_stack([trace[c] for c in TRACE_COLUMNS]))


def plot_logs(out_dir: Path, names: list[str], results: list[dict]) -> list[Path]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    for name, r in zip(names, results):
        tr = r['trace']
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
        ax[0].plot(tr['t'], tr['speed_ref'] * RPM_PER_RAD_S, 'k--', lw=1, label='speed_ref')
        ax[0].plot(tr['t'], tr['speed'] * RPM_PER_RAD_S, lw=1, label='speed')
        ax[0].set_ylabel('speed [r/min]')
        ax[0].legend(loc='best')
        ax[1].plot(tr['t'], tr['i_q'], lw=1)
        ax[1].set_ylabel('i_q [A]')
        ax[2].plot(tr['t'], tr['d1_hat'], lw=1)
        ax[2].set_ylabel('d1_hat [rad/s²]')
        ax[2].set_xlabel('t [s] (from the first /speed_ref)')
        fig.suptitle(name)
        fig.tight_layout()
        paths.append(out_dir / f'{name}.png')
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    if len(results) > 1:
        fig, ax = plt.subplots(figsize=(9, 4))
        for name, r in zip(names, results):
            ax.plot(r['trace']['t'], r['trace']['speed'] * RPM_PER_RAD_S, lw=1, label=name)
        ax.set_xlabel('t [s]')
        ax.set_ylabel('speed [r/min]')
        ax.legend(loc='best')
        fig.tight_layout()
        paths.append(out_dir / 'compare_speed.png')
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def _out_dir(option: str, path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(option, f'cannot create {path} ({exc.strerror})') from None
    return path


def parse_args(argv=None) -> argparse.Namespace:
    p = ArgumentParser(prog='analyze', description=__doc__.split('\n\n')[0])
    p.add_argument('logs', nargs='+', help='bag directories or .mcap files')
    p.add_argument('--json', type=Path, help='write metrics and counts as JSON here')
    p.add_argument('--plots', type=Path, help='write speed/i_q/d1_hat plots (PNG) here')
    p.add_argument('--csv', type=Path, help='write one trace CSV per log here')
    p.add_argument('--namespace', default='', metavar='NS',
                   help="the axis's namespace in the log (closed_loop --axes: /axis0, ...); "
                        'default: the root namespace')
    p.add_argument('--sample-period', type=float, metavar='TS',
                   help="time base = the drive's sample counter x TS [s] (lockstep logs "
                        "on the wall clock; a log with motor_sim's /clock: by itself)")
    p.add_argument('--motor', type=Path, metavar='FILE',
                   help='motor file whose limits (i_max, i_trip, V_dc) the run status uses '
                        '(default: the package config/motor.yaml)')
    p.add_argument('--status-band', type=float, metavar='RPM', default=None,
                   help='floor of the status band in r/min (default 10)')
    p.add_argument('--status-band-rel', type=float, metavar='FRACTION', default=None,
                   help='status band as a fraction of |setpoint| (default 0.02)')
    return p.parse_args(argv)


def _limits(motor_file: Path | None):
    from pmsm_control.model.params import load_motor_file

    if motor_file is None:
        from pmsm_control.config_files import config_dir
        try:
            motor_file = config_dir() / 'motor.yaml'
        except ConfigError:
            raise ConfigError('--motor', 'no default motor file found; pass --motor') from None
    return load_motor_file(motor_file)[1]


@exit_on_config_error
def main(argv=None) -> int:
    args = parse_args(argv)
    if args.sample_period is not None:
        check_number('--sample-period', args.sample_period, minimum=0.0, strict=True)
    options = {}
    if args.status_band is not None:
        options['band_abs_rpm'] = check_number('--status-band', args.status_band, minimum=0.0)
    if args.status_band_rel is not None:
        options['band_rel'] = check_number('--status-band-rel', args.status_band_rel,
                                           minimum=0.0)
    limits = _limits(args.motor)
    results = []
    for path in args.logs:
        results.append(analyze_log(path, args.sample_period, limits, options,
                                   args.namespace))
        for w in results[-1]['warnings']:
            print(f'warning: {w}', file=sys.stderr)
    names = _names(args.logs)
    print(format_table(names, results))
    if args.csv:
        out = _out_dir('--csv', args.csv)
        for name, r in zip(names, results):
            write_csv(out / f'{name}.csv', r['trace'])
    if args.plots:
        plot_logs(_out_dir('--plots', args.plots), names, results)
    if args.json:
        doc = {'logs': [{'name': n, 'path': r['path'], 'files': r['files'],
                         **r['status'].as_dict(), 'metrics': r['metrics'],
                         'ripple': r['ripple'],
                         'counts': r['counts'], 'duration_s': r['duration_s'],
                         'time_base': r['time_base'], 'warnings': r['warnings']}
                        for n, r in zip(names, results)],
               'settings': {'limits': {'V_dc': limits.V_dc, 'i_max': limits.i_max,
                                       'i_trip': limits.i_trip}, 'status_options': options}}
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(doc, indent=2) + '\n')
        except OSError as exc:
            raise ConfigError('--json', f'cannot write {args.json} ({exc.strerror})') from None
    return 0


if __name__ == '__main__':
    sys.exit(main())
