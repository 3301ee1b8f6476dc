"""closed_loop's parameter files (bringup/run_setup.py) on simulated time and on the
wall clock (``--sim-clock``): who publishes /clock, who follows it, what is recorded."""
import pytest
import yaml

from pmsm_control.bringup.closed_loop import axes_of, parse_args
from pmsm_control.bringup.run_setup import Setup


def params(tmp_path, *argv) -> dict:
    args = parse_args(['--out', str(tmp_path / 'out'), *argv])
    args.axes_list = axes_of(args)
    docs = Setup(args, args.axes_list[0]).params()
    # as the nodes read them: the parameter file's YAML
    return {name: next(iter(yaml.safe_load(yaml.safe_dump(doc)).values()))['ros__parameters']
            for name, doc in docs.items()}


@pytest.mark.parametrize('argv,sim', [((), True), (('--sim-clock', 'off'), False),
                                      (('--mode', 'realtime'), False)],
                         ids=['lockstep', 'lockstep-sim-clock-off', 'realtime'])
def test_only_one_axis_in_lockstep_runs_on_the_simulated_clock_unless_turned_off(
        tmp_path, argv, sim):
    p = params(tmp_path, *argv)
    assert p['motor_sim']['publish_clock'] is sim
    for name in ('drive_bridge', 'speed_controller', 'mcap_recorder'):
        assert p[name].get('use_sim_time', False) is sim, name
    assert ('/clock' in p['mcap_recorder']['topics']) is sim


def test_a_bad_sim_clock_value_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        parse_args(['--sim-clock', 'on'])
    assert exc.value.code == 2 and '--sim-clock' in capsys.readouterr().err
