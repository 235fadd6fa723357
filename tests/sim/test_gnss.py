"""GNSS receiver model: the NMEA stream against an independent parser (pynmea2), the error model
by fix quality, scripted outages, receiver faults, and a real pty read by pyserial."""
import math
import os
from pathlib import Path

import numpy as np
import pynmea2
import pytest
import serial

from rowpilot.errors import ConfigError
from rowpilot.sim import Degradation, GnssParams, GnssState, PtyPort, gnss_epoch, geodetic_to_enu
from rowpilot.sim.gnss import checksum

DATUM = (31.4667, -83.5167, 110.0)
T0 = 1_780_308_000_000_000_000


def _stream(params, n, seed=1, v=(1.0, 0.2)):
    st = GnssState(seed=seed)
    out, reps = [], []
    dt = int(1e9 / params.rate_hz)
    for k in range(n):
        t = T0 + k * dt
        ant = (v[0] * k * dt * 1e-9, v[1] * k * dt * 1e-9, 1.6)
        st, b, rep = gnss_epoch(st, t, ant, v, 0.2, DATUM, params)
        out.append(b)
        reps.append((rep, ant))
    return st, b"".join(out), reps


def test_every_sentence_parses_with_pynmea2_and_every_checksum_is_valid():
    params = GnssParams(rate_hz=10, script=(Degradation(5, 8, "float"), Degradation(10, 12, "single"),
                                           Degradation(14, 15, "none")))
    _, data, _ = _stream(params, 200)
    assert data.endswith(b"\r\n")
    lines = data.split(b"\r\n")[:-1]
    assert len(lines) == 200 * 5
    kinds = {}
    for raw in lines:
        s = raw.decode("ascii")
        assert s.startswith("$GN") and len(s) <= 82 + 20     # high-precision NMEA runs past 82, as the F9P's does
        body, star, cs = s[1:].partition("*")
        assert star and cs == checksum(body)
        msg = pynmea2.parse(s, check=True)
        kinds[msg.sentence_type] = kinds.get(msg.sentence_type, 0) + 1
    assert kinds == {"RMC": 200, "VTG": 200, "GGA": 200, "GST": 200, "HDT": 200}


def test_gga_quality_follows_the_script_and_rtk_reconverges_through_float():
    params = GnssParams(rate_hz=2, reconverge_s=10, script=(Degradation(30, 60, "single"),))
    _, data, reps = _stream(params, 200)
    q = [pynmea2.parse(l.decode()).gps_qual for l in data.split(b"\r\n")[:-1] if b"GGA" in l]
    t = np.arange(200) / 2.0
    q = np.array(q)
    assert (q[t < 30] == 4).all()                       # RTK fixed
    assert (q[(t >= 30) & (t < 60)] == 1).all()         # RTK lost for 30 s: single
    assert (q[(t >= 60) & (t < 70)] == 5).all()         # float while it re-converges
    assert (q[t >= 70] == 4).all()


@pytest.mark.parametrize("quality,lo,hi", [("fixed", 0.01, 0.02), ("float", 0.10, 0.30), ("single", 1.0, 3.0)])
def test_position_error_by_fix_quality(quality, lo, hi):
    """Decoded GGA positions minus the true antenna: horizontal 1σ per axis within the issue's band."""
    params = GnssParams(rate_hz=10, quality=quality)
    errs = []
    for seed in range(4):
        _, data, reps = _stream(params, 900, seed=seed)
        ggas = [pynmea2.parse(l.decode()) for l in data.split(b"\r\n")[:-1] if b"GGA" in l]
        for g, (rep, ant) in zip(ggas, reps):
            e, n, _ = geodetic_to_enu(g.latitude, g.longitude, 0.0, *DATUM)
            errs.append((e - ant[0], n - ant[1]))
    errs = np.array(errs)
    sigma = np.sqrt((errs ** 2).mean())
    assert lo <= sigma <= hi, sigma


def test_hdt_is_the_true_heading_and_rmc_speed_the_true_speed():
    _, data, _ = _stream(GnssParams(rate_hz=5), 50, v=(0.0, 1.5))
    lines = [pynmea2.parse(l.decode()) for l in data.split(b"\r\n")[:-1]]
    hdt = [float(m.heading) for m in lines if m.sentence_type == "HDT"]
    yaw_deg = math.degrees(0.2)
    assert np.allclose(hdt, (90 - yaw_deg) % 360, atol=0.6)
    rmc = [m for m in lines if m.sentence_type == "RMC"]
    assert np.allclose([m.spd_over_grnd * 0.514444 for m in rmc], 1.5, atol=0.03)
    # due north; Doppler noise of ~0.0075 m/s across the track at 1.5 m/s: ~0.3° (5σ bound)
    cog = np.array([(m.true_course + 180) % 360 - 180 for m in rmc])
    assert np.abs(cog).max() < 1.5 and np.abs(cog).max() > 0.01


DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "nmea"


def _real_static_speeds(path, mode):
    """Speeds (m/s) and courses of a real receiver's RMC sentences in one mode, standing still."""
    speeds, courses = [], []
    for line in path.read_text(errors="replace").splitlines():
        i = line.find("$")
        if i < 0 or line[i + 3:i + 6] != "RMC":
            continue
        try:
            m = pynmea2.parse(line[i:])
        except pynmea2.ParseError:
            continue
        if m.status == "A" and m.mode_indicator == mode:
            speeds.append(float(m.spd_over_grnd) * 0.514444)
            courses.append(m.true_course)
    return np.array(speeds), courses


@pytest.mark.parametrize("quality,log,mode", [
    ("fixed", "nmea_navsat_driver/f9p-rtk-fixed.log", "R"),   # an F9P in RTK fixed
    ("single", "gpsd/ublox-zed-f9p-nmea.log", "A"),           # an F9P without corrections
])
def test_speed_at_standstill_matches_a_real_f9p_and_its_course_is_empty(quality, log, mode):
    path = DATA / log
    if not path.exists():
        pytest.skip(f"real NMEA log not found in {DATA} (../shared/data/nmea)")
    real, real_courses = _real_static_speeds(path, mode)
    assert real.size >= 9 and all(c is None for c in real_courses)   # u-blox: no course at standstill
    params = GnssParams(rate_hz=2, quality=quality)
    speeds, courses = [], []
    for seed in range(6):
        _, data, _ = _stream(params, 120, seed=seed, v=(0.0, 0.0))
        for m in (pynmea2.parse(l.decode()) for l in data.split(b"\r\n")[:-1] if b"RMC" in l):
            speeds.append(float(m.spd_over_grnd) * 0.514444)
            courses.append(m.true_course)
    med, real_med = np.median(speeds), np.median(real)
    assert 0.7 * real_med < med < 1.4 * real_med, (med, real_med)
    assert all(c is None for c in courses)


def test_course_error_scales_with_fix_quality_and_one_over_speed_and_is_garbage_at_standstill():
    def course_errors(quality, speed, cog_min=0.15, n=600):
        params = GnssParams(rate_hz=10, quality=quality, cog_min_speed_mps=cog_min)
        v = (speed * math.sin(0.3), speed * math.cos(0.3))        # course 0.3 rad east of north
        _, data, reps = _stream(params, n, seed=2, v=v)
        c = np.array([r.course_deg for r, _ in reps], dtype=float)
        return (c - math.degrees(0.3) + 180) % 360 - 180
    rms = {(q, v): float(np.sqrt(np.mean(course_errors(q, v) ** 2))) for q in ("fixed", "single") for v in (0.5, 2.0)}
    # σ_course ≈ σ_v / speed: fixed 0.006 m/s -> 0.7° at 0.5 m/s, 0.2° at 2 m/s; single three times worse
    assert 0.4 < rms[("fixed", 0.5)] < 1.1 and 0.12 < rms[("fixed", 2.0)] < 0.35
    assert 2.8 < rms[("fixed", 0.5)] / rms[("fixed", 2.0)] < 4.5
    assert 2.0 < rms[("single", 0.5)] / rms[("fixed", 0.5)] < 4.0
    # a receiver that always prints the course (cog_min_speed_mps=0): at standstill it points anywhere
    e = course_errors("fixed", 0.0, cog_min=0.0)
    assert np.isfinite(e).all() and np.abs(e).mean() > 45.0


def test_hdt_degrades_in_float_and_is_empty_without_a_carrier_solution():
    def hdt(quality):
        _, data, _ = _stream(GnssParams(rate_hz=10, quality=quality), 300, v=(0.0, 1.0))
        return [pynmea2.parse(l.decode()).heading for l in data.split(b"\r\n")[:-1] if b"HDT" in l]
    true = (90 - math.degrees(0.2)) % 360
    fixed, flt = (np.array(hdt(q), float) - true for q in ("fixed", "float"))
    assert 0.1 < fixed.std() < 0.2 and 0.8 < flt.std() < 1.6
    assert all(h is None for h in hdt("single"))


def test_faults_garble_and_truncate_lines_at_the_set_rates_and_are_counted():
    params = GnssParams(rate_hz=10, garble_probability=0.05, truncate_probability=0.03)
    st, data, _ = _stream(params, 400)
    bad = 0
    good = 0
    for line in data.split(b"\r\n"):
        # truncated sentences lose their CR/LF and run into the next one
        for part in line.split(b"$")[1:]:
            s = "$" + part.decode("ascii", errors="replace")
            try:
                pynmea2.parse(s, check=True)
                good += 1
            except (pynmea2.ParseError, pynmea2.ChecksumError, ValueError, AttributeError, TypeError):
                bad += 1
    n = 400 * 5
    assert st.faulty == bad and st.garbled > st.truncated > 0
    assert 0.05 * n < bad < 0.11 * n and good == n - bad


def test_nmea_written_into_a_pty_is_read_back_by_pyserial():
    _, data, _ = _stream(GnssParams(rate_hz=10), 20)
    with PtyPort() as port:
        with serial.Serial(port.path, 115200, timeout=2) as ser:
            sent = 0
            while sent < len(data):
                sent += port.write(data[sent:sent + 512])
            got = b""
            while len(got) < len(data):
                chunk = ser.read(len(data) - len(got))
                assert chunk, "timed out reading the pty"
                got += chunk
    assert got == data


def test_bad_parameters_are_rejected_with_their_name():
    with pytest.raises(ConfigError, match="rate_hz: expected 1-10 Hz, found 20"):
        GnssParams(rate_hz=20)
    with pytest.raises(ConfigError, match="quality"):
        Degradation(0, 1, "rtk")
