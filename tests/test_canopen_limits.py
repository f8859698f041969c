"""Every SDO-writable object has a physical range in the EDS (LowLimit/HighLimit, each with its
source in protocol/objects.py), and the device refuses a write outside it with the CiA 301 abort
code, through canopen's own SDO client on a virtual bus; issue 18's loop gains of 0 and 2^32-1,
which left the valve at its open stop or chattering, among them."""

from __future__ import annotations

import can
import canopen
import pytest
from canopen_rig import served_controller

from lvvactl.controller import od_check
from lvvactl.hil import assemble
from lvvactl.hil.canopen_master import gain_writes
from lvvactl.hil.scenario import load_scenario
from lvvactl.protocol import objects

NID = 0x12  # the exhaust valve's controller (exhaust-1khz: valve 2)
TOO_HIGH, TOO_LOW = 0x06090031, 0x06090032
TYPE_RANGE = {objects.BOOLEAN: (0, 1), objects.INTEGER8: (-2**7, 2**7 - 1),
              objects.INTEGER16: (-2**15, 2**15 - 1), objects.INTEGER24: (-2**23, 2**23 - 1),
              objects.INTEGER32: (-2**31, 2**31 - 1), objects.UNSIGNED8: (0, 2**8 - 1),
              objects.UNSIGNED16: (0, 2**16 - 1), objects.UNSIGNED32: (0, 2**32 - 1)}
WRITABLE = [o for o in objects.flat().values() if o.access == "rw"]


@pytest.fixture
def rig(request):
    """The controller node's CANopen side on a virtual bus, served by a thread, and canopen's
    master (RemoteNode from the shipped EDS) on a second connection."""
    channel = f"lim-{request.node.name}"
    with served_controller(channel) as (node, _):
        net = canopen.Network(can.Bus(interface="virtual", channel=channel))
        net.connect()
        master = net.add_node(NID, str(od_check.shipped_eds()))
        yield node, master
        net.disconnect()


def _abort(fn) -> int | None:  # noqa: ANN001
    try:
        fn()
    except canopen.SdoAbortedError as exc:
        return exc.code
    return None


def _var(master, o: objects.Obj):  # noqa: ANN001, ANN202
    entry = master.sdo[o.index]
    return entry if o.sub == 0 and not isinstance(
        master.object_dictionary[o.index], canopen.objectdictionary.ODRecord |
        canopen.objectdictionary.ODArray) else entry[o.sub]


def test_every_writable_object_has_a_range_and_its_source():
    assert len(WRITABLE) > 30
    for o in WRITABLE:
        assert o.low is not None and o.high is not None, (hex(o.index), o.sub, o.name)
        assert len(o.limits) > 10, (hex(o.index), o.sub, o.name)
        lo, hi = TYPE_RANGE[o.dtype]
        assert lo <= o.low <= o.high <= hi, (hex(o.index), o.sub, o.name)


def test_the_eds_carries_the_table_s_limits():
    """In the file (LowLimit/HighLimit of each section), and as canopen reads it where its
    parser knows the type (not INTEGER24, whose limits are its 24 bits anyway)."""
    import configparser

    eds = configparser.ConfigParser(strict=False)
    eds.optionxform = str
    eds.read(od_check.shipped_eds())
    od = od_check.load(NID)
    for o in WRITABLE:
        rec = isinstance(od[o.index], canopen.objectdictionary.ODRecord |
                         canopen.objectdictionary.ODArray)
        section = eds[f"{o.index:04X}sub{o.sub:X}" if rec else f"{o.index:04X}"]
        assert (int(section["LowLimit"], 0), int(section["HighLimit"], 0)) == (o.low, o.high)
        var = od[o.index][o.sub] if rec else od[o.index]
        if o.dtype != objects.INTEGER24:
            assert (var.min, var.max) == (o.low, o.high), (hex(o.index), o.sub)


def test_a_write_past_either_end_is_aborted_and_changes_nothing(rig):
    node, m = rig
    m.sdo.RESPONSE_TIMEOUT = 0.5
    tried = 0
    for o in WRITABLE:
        var = _var(m, o)
        lo, hi = TYPE_RANGE[o.dtype]
        before = var.raw
        for value, code in ((o.low - 1, TOO_LOW), (o.high + 1, TOO_HIGH)):
            if not lo <= value <= hi:
                continue  # the type itself holds nothing past this end
            raw = var.od.encode_raw(value)
            assert _abort(lambda r=raw, i=o.index, s=o.sub: m.sdo.download(i, s, r)) == code, (
                hex(o.index), o.sub, o.name, value)
            assert var.raw == before, (hex(o.index), o.sub)
            tried += 1
    assert tried > 30


def test_issue_18s_loop_gains_are_refused_and_the_loop_keeps_its_own(rig):
    node, m = rig
    v = node.valves[2]
    for (index, sub), (const, _) in objects.GAIN_OBJECTS.items():
        before = getattr(v.consts, const)
        var = m.sdo[index][sub]
        assert _abort(lambda var=var: setattr(var, "raw", 2**32 - 1)) == TOO_HIGH, const
        if objects.LIMITS[(index, sub)].low > 0:  # Vp and Pp: 0 is no loop at all
            assert _abort(lambda var=var: setattr(var, "raw", 0)) == TOO_LOW, const
        assert getattr(v.consts, const) == before, const
    # inside the range: taken, in SI through the object's scale (1e-6 A s/m a unit)
    m.sdo[0x2381][1].raw = 5_000_000  # (12.0 A·s/m, as before, damps the 1 kHz loop at
    assert v.consts.vel_gain == pytest.approx(5.0)  # ζ < 0.45: now refused, MIN_DAMPING)


def test_a_stable_loop_damped_too_little_is_refused(rig):
    """The EDS's own default Pp (200 1/s) written to the 1 kHz loop: stable (|z| 0.88) but
    damped at ζ 0.35; every landing after it was 0.099 m/s in an outside attack (the bound is
    0.05). Aborted 0x06090030, the loop keeps its own; the shipped value is taken back."""
    from lvvactl.controller import stability

    node, m = rig
    v = node.valves[2]
    before = v.consts.pos_gain
    pp = m.sdo[0x2382][1]
    assert _abort(lambda: setattr(pp, "raw", 200_000_000)) == 0x06090030
    assert v.consts.pos_gain == before
    assert stability.damping(v.consts._replace(pos_gain=200.0), v.motor_gain) < \
        stability.MIN_DAMPING <= stability.damping(v.consts, v.motor_gain)
    pp.raw = round(before * 1e6)  # its own value again: taken
    assert v.consts.pos_gain == pytest.approx(before)


@pytest.mark.parametrize("scenario", ["leg-10hz", "exhaust-1khz", "leg-4valve"])
def test_what_the_master_downloads_from_a_gains_file_lies_inside_the_eds(scenario):
    """A gains file that loads is a configuration the drive takes (the gains' ranges are the
    objects')."""
    table = objects.flat()
    for setup in assemble.setups_for(load_scenario(scenario)):
        for index, sub, raw, name in gain_writes(setup):
            o = table[(index, sub)]
            assert o.low <= raw <= o.high, (scenario, setup.valve.name, name, raw)


def test_limits_and_gains_are_taken_seated_only(rig):
    """Outside attacks (issue 18): a peak current of 0.1 A (0x2110, in its range) written
    while the valve was open dropped it on its seat at 0.07-0.10 m/s; a gain sequence each of
    whose sets was stable landed one at 0.84 m/s. The loop's gains and limits are taken with
    the valve at rest on its seat only (0x08000022 otherwise: the master writes again), where
    the firmware judges the new set before it takes it."""
    from lvvactl.controller import cascade

    node, m = rig
    v = node.valves[2]
    i_peak, vel_gain = v.consts.i_peak, v.consts.vel_gain
    s, si = v.state
    si[cascade.MODE] = cascade.OPEN  # the valve 3 mm up
    v.last_counts = round(3e-3 / v.consts.enc_res)
    for var, raw in ((m.sdo[0x2110], 1200), (m.sdo[0x2111], 100), (m.sdo[0x2112], 500),
                     (m.sdo[0x2120], 900), (m.sdo[0x2381][1], 5_000_000)):
        assert _abort(lambda var=var, raw=raw: setattr(var, "raw", raw)) == 0x08000022
    assert v.consts.i_peak == i_peak and v.consts.vel_gain == vel_gain  # the loop's own
    si[cascade.MODE] = cascade.SEATED  # closed and on its seat
    v.last_counts = 0
    m.sdo[0x2110].raw = 1200
    assert v.consts.i_peak == pytest.approx(12.0)
    m.sdo[0x2381][1].raw = 5_000_000
    assert v.consts.vel_gain == pytest.approx(5.0)


def test_limit_sets_whose_opening_lands_hard_are_refused(rig):
    """Each write in its range, the set they make not (outside attack, measured at 1 kHz): a
    time at peak of 1 ms, then a continuous current of 0.1 A, folded the braking current back
    and landed every opening at 0.748 m/s: the second write is refused now. (A following-error
    window of 18 counts faulted each crack and landed it at 0.081 m/s, refused too, until the
    latching tick stopped pushing towards the reference: the fault now closes from where the
    valve is, 0.002 m/s on the model, so the judge takes it: test_a_tight_following_...)"""
    node, m = rig
    v = node.valves[2]
    m.sdo[0x2112].raw = 1  # 1 ms at peak: with the continuous current as it is, a soft landing
    assert v.consts.i2t_budget > 0.0
    cont = v.consts.i_cont
    assert _abort(lambda: setattr(m.sdo[0x2111], "raw", 10)) == 0x06090030
    assert v.consts.i_cont == cont
    assert node.co.devices[2].refused_gains == 1
    # a peak below the continuous current (0x2111 above 0x2110 is refused the same way): the
    # fold-back would raise the limit
    assert _abort(lambda: setattr(m.sdo[0x2110], "raw", m.sdo[0x2111].raw - 1)) == TOO_LOW


def test_a_tight_following_error_window_faults_each_crack_and_lands_softly(rig):
    """0x2120 = 18 counts (in its range): every opening's crack is a following error. The
    judge runs its model's standard opening with it (faulting allowed: a tracking window's
    job), which lands at 0.002 m/s, so the write is taken; the valve's model shows why (before
    the latching tick's fix it was lifted 47 um and dropped at 0.075 m/s, and refused)."""
    import dataclasses

    from lvvactl.hil import assemble
    from lvvactl.hil.run import run_setup
    from lvvactl.hil.scenario import Event, load_scenario
    from lvvactl.hil.trace import CHANNELS

    node, m = rig
    v = node.valves[2]
    m.sdo[0x2120].raw = 18
    assert v.consts.follow_limit == pytest.approx(18e-6) and node.co.devices[2].refused_gains == 0
    setup = assemble.setups_for(load_scenario("exhaust-1khz"))[0]
    tight = dataclasses.replace(setup, ctrl_consts=setup.ctrl_consts._replace(follow_limit=18e-6))
    a = run_setup(tight, [Event(time_s=0.01, valve="exhaust", lift_m=0.0055, rise_time_s=0.016,
                                hold_s=0.024)], 0.2).data
    x, seat_v = a[:, list(CHANNELS).index("x")], a[:, list(CHANNELS).index("seat_v")]
    assert x.max() < 1e-4 and -seat_v.min() < 0.05, (x.max(), seat_v.min())


def test_gains_whose_opening_lands_hard_on_the_valves_model_are_refused(rig):
    """An acceleration feed-forward of 0 (its EDS LowLimit; feed-forwards move no pole, so
    the stability check passed it): every opening went to 7.21 mm against 6.24 and landed at
    0.68 m/s (1 kHz; 0.29 m/s at 3 kHz), outside attack. The device runs its model's standard
    opening with the new set before it takes it (hil.gains_judge, as for a gains file); measured
    on exhaust-1khz: Aff at 0.9x its m/kf lands at 0.063 m/s, 0.95-1.25x within 0.05."""
    node, m = rig
    v = node.valves[2]
    dev = node.co.devices[2]
    aff = v.consts.acc_ff
    var = m.sdo[0x2382][3]
    assert _abort(lambda: setattr(var, "raw", 0)) == 0x06090030
    assert _abort(lambda: setattr(var, "raw", round(0.85 * aff * 1e9))) == 0x06090030
    assert v.consts.acc_ff == aff and dev.refused_gains == 2
    var.raw = round(1.1 * aff * 1e9)  # inside what lands softly: taken
    assert v.consts.acc_ff == pytest.approx(1.1 * aff, rel=1e-6)


def test_a_profile_position_move_is_never_faster_than_the_loop_is_proven_at(rig):
    """0x6081 at its EDS maximum (1e8 x 0.1 counts/s) planned a 6 mm move in a few ticks:
    the valve went to 9.85 mm and landed at 0.54 m/s (outside attack, 1 kHz). A move is
    planned at most at the mean speed of the standard opening the gains in force were judged
    on (hil.gains_judge.standard_speed: 5.52 mm in 16 ms, 0.345 m/s)."""
    from lvvactl.controller import cascade
    from lvvactl.hil import gains_judge

    node, m = rig
    v = node.valves[2]
    setup = assemble.setups_for(load_scenario("exhaust-1khz"))[0]
    assert v.move_speed_max == pytest.approx(gains_judge.standard_speed(setup))
    assert v.move_speed_max < 0.4
    for cw in (0x06, 0x07, 0x0F):
        m.sdo[0x6040].raw = cw
    m.sdo[0x6060].raw = 1
    m.sdo[0x6081].raw = 100_000_000  # 10 m/s asked
    m.sdo[0x607A].raw = 6240
    v.pending.clear()
    m.sdo[0x6040].raw = 0x1F
    _, action, lift, rise, _ = v.pending[-1]
    assert action == cascade.OPEN_ACTION and lift == pytest.approx(6.24e-3)
    assert rise == pytest.approx(6.24e-3 / v.move_speed_max, rel=1e-6)  # 18 ms, not 0.6
