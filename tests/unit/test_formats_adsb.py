"""ADS-B formats: ISO-8601 and epoch times, SBS-1 text, readsb snapshots, empty imports."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import pytest

from aatc.scenario.adsb import AdsbError, guess_format, import_adsb
from aatc.scenario.formats.sbs import Report, SbsDecoder, format_sbs

ROOT = Path(__file__).resolve().parents[2]
TRACK = ROOT.parent / "shared" / "data" / "london_heathrow_adsb.json.gz"
LONDON_40KM = (-0.4162, 51.3275, 0.1610, 51.6869)
T0 = 1_600_000_000.0


def _track() -> list[tuple[float, float, float, float]]:
    """(t, lng, lat, alt_ft): an aircraft flying east at about 100 m/s, a report each 5 s."""
    return [(T0 + 5 * k, -0.2 + 0.0072 * k, 51.5, 1000 + 10 * k) for k in range(12)]


def _iso(t: float, style: str) -> str:
    d = datetime.fromtimestamp(t, UTC)
    return {"pandas": str(d), "z": d.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "naive": d.replace(tzinfo=None).isoformat()}[style]  # fmt: skip


@pytest.mark.parametrize("style", ["pandas", "z", "naive", "s", "ms", "us", "ns"])
def test_csv_times_iso_8601_and_epoch_units(style: str) -> None:
    rows = ["timestamp,icao24,callsign,latitude,longitude,altitude"]
    for t, lng, lat, alt in _track():
        if style in ("s", "ms", "us", "ns"):
            ts = str(int(t * {"s": 1, "ms": 1e3, "us": 1e6, "ns": 1e9}[style]))
        else:
            ts = _iso(t, style)
        rows.append(f"{ts},abc123,TEST1,{lat},{lng},{alt}")
    res = import_adsb("\n".join(rows), "csv", step_s=10.0)
    assert res.t0_epoch_s == pytest.approx(T0) and not res.skipped
    assert [e["uid"] for e in res.entries] == ["TEST1"]
    assert res.entries[0]["times"] == [0, 10, 20, 30, 40, 50, 55]


def test_a_bad_time_is_named() -> None:
    text = "time,icao24,lat,lon,altitude\nyesterday,abc,51.5,-0.1,1000\n"
    res = import_adsb(text, "opensky-csv")
    assert res.skipped == ["row 0 (abc): missing or bad timestamp 'yesterday'"]


def _sbs_text() -> str:
    lines = ["SEL,,496,2286,4CA4E5,27215,2010/02/19,18:06:07.710,2010/02/19,18:06:07.710,RYR1427"]
    for t, lng, lat, alt in _track():
        lines += format_sbs(Report(t, "abc123", "TEST1", lng, lat, alt, 194.0, 90.0, 120.0))
    lines.insert(8, "MSG,3,1,1,ABC123,1,2020/09/13,12:26:50.000,2020/09/13,12:26:50.000,,x,,,,,")
    return "\n".join(lines) + "\n"


def test_sbs_text() -> None:
    text = _sbs_text()
    assert guess_format("feed.txt", text) == "sbs"
    res = import_adsb(text, "sbs", step_s=10.0)
    assert [e["uid"] for e in res.entries] == ["TEST1"]
    assert res.entries[0]["times"] == [0, 10, 20, 30, 40, 50, 55]
    assert res.t0_epoch_s == pytest.approx(T0)
    assert res.entries[0]["waypoints"][0]["alt"] == pytest.approx(1000 * 0.3048, abs=0.1)
    assert len(res.skipped) == 1 and res.skipped[0].startswith("line 9: abc123: bad number")
    assert res.filtered["SEL lines (no position)"] == 1
    assert res.filtered["velocity messages"] == 12


def test_sbs_decoder_keeps_callsign_altitude_and_velocity_between_messages() -> None:
    dec = SbsDecoder()
    head = "1,1,4CA2D6,1,2018/01/12,13:00:00.000,2018/01/12,13:00:00.000"
    assert dec.feed(f"MSG,1,{head},RYR12,,,,,,,,,,,") is None
    assert dec.feed(f"MSG,5,{head},,3000,,,,,,,0,0,0,0") is None
    assert dec.feed(f"MSG,4,{head},,,250,270.0,,,-640,,,,,") is None
    r = dec.feed(f"MSG,3,{head},,,,,51.47,-0.45,,,0,0,0,0")
    assert r is not None and r.callsign == "RYR12" and r.alt_ft == 3000 and r.gs_kt == 250
    assert r.track_deg == 270 and r.vrate_fpm == -640 and r.icao24 == "4ca2d6"
    assert r.t_s == datetime(2018, 1, 12, 13, tzinfo=UTC).timestamp()
    with pytest.raises(ValueError, match="hex ident"):
        dec.feed("MSG,3,1,1,,1,2018/01/12,13:00:00.000,,,,,,,,,,,,,,")
    with pytest.raises(ValueError, match="date/time"):
        dec.feed("MSG,3,1,1,AB,1,12/01/2018,13:00,,,,100,,,51,0,,,,,,")


def _snapshot(now: float, lng: float, seen_pos: float = 0.5) -> dict:
    return {"now": now, "messages": 100, "aircraft": [
        {"hex": "abc123", "flight": "TEST1   ", "alt_baro": 1000, "gs": 194, "track": 90,
         "lat": 51.5, "lon": lng, "seen_pos": seen_pos, "baro_rate": 0},
        {"hex": "def456", "alt_baro": 30000},  # Mode S only: no position
        {"hex": "aaa111", "alt_baro": "ground", "lat": 51.47, "lon": -0.45, "seen_pos": 1},
    ]}  # fmt: skip


def test_readsb_snapshots_file_and_folder(tmp_path: Path) -> None:
    snaps = [_snapshot(T0 + 5 * k + 0.5, -0.2 + 0.0072 * k) for k in range(12)]
    snaps.append(_snapshot(T0 + 60.5, -0.2 + 0.0072 * 11, seen_pos=5.5))  # a repeat
    text = json.dumps(snaps)
    assert guess_format("aircraft.json", json.dumps(snaps[0])) == "readsb"
    res = import_adsb(text, "readsb", step_s=10.0, below_ft=None)
    uids = [e["uid"] for e in res.entries]
    assert uids == ["aaa111", "TEST1"]  # by start time: the parked one was heard first
    assert res.entries[1]["times"] == [0, 10, 20, 30, 40, 50, 55]
    assert res.filtered["aircraft without a position"] == 13
    assert res.filtered["positions repeated from an earlier snapshot"] >= 1
    one = import_adsb(json.dumps(snaps[0]), "readsb")
    assert one.read == 3 and not one.entries  # one snapshot: single points, no track
    folder = tmp_path / "snaps"
    folder.mkdir()
    for k, s in enumerate(snaps):
        (folder / f"aircraft-{k:03d}.json").write_text(json.dumps(s))
    out = tmp_path / "m.json"
    proc = _aatc("import", "adsb", str(folder), "--below-ft", "5000", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "readsb:" in proc.stdout and "2 track(s) written" in proc.stdout
    assert [e["uid"] for e in json.loads(out.read_text())["mannedAviation"]] == uids


def _aatc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_an_import_that_keeps_nothing_exits_2_and_says_why(tmp_path: Path) -> None:
    src = tmp_path / "t.csv"
    rows = ["timestamp,icao24,latitude,longitude,altitude"]
    rows += [f"{_iso(t, 'pandas')},abc123,{lat},{lng},{alt}" for t, lng, lat, alt in _track()]
    src.write_text("\n".join(rows))
    out = tmp_path / "m.json"
    proc = _aatc("import", "adsb", str(src), "--bbox", "10,10,11,11", "-o", str(out))
    assert proc.returncode == 2 and "no track kept" in proc.stderr and "--bbox" in proc.stderr
    assert "12 outside the bounding box" in proc.stdout and not out.exists()
    src.write_text("timestamp,icao24,latitude,longitude,altitude\nnever,a,1,2,3\n")
    proc = _aatc("import", "adsb", str(src), "-o", str(out))
    assert proc.returncode == 2 and "unreadable" in proc.stderr and not out.exists()
    # The ISO file imports (what `traffic` and pandas write): non-empty, exit 0.
    src.write_text("\n".join(rows))
    proc = _aatc("import", "adsb", str(src), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(out.read_text())["mannedAviation"]) == 1


def test_not_sbs_is_a_clear_error() -> None:
    with pytest.raises(AdsbError, match="no MSG line"):
        import_adsb("hello\nworld\n", "sbs")
    with pytest.raises(AdsbError, match=r"aircraft\.json"):
        import_adsb('{"now": 1}', "readsb")


def _real() -> list[dict]:
    if not TRACK.exists():
        pytest.skip(f"real data not found at {TRACK} (../shared/data relative to the repository)")
    return json.loads(gzip.decompress(TRACK.read_bytes()))


def test_the_real_track_as_sbs_and_as_iso_csv_imports_as_the_json_does(tmp_path: Path) -> None:
    recs = _real()
    ref = import_adsb(json.dumps(recs), "traffic-json", bbox=LONDON_40KM)
    lines = []
    for r in recs:
        rep = Report(r["timestamp"] / 1000, r["icao24"], r["callsign"], r["longitude"],
                     r["latitude"], r["altitude"], r["groundspeed"], r["track"],
                     r["vertical_rate"])  # fmt: skip
        lines += format_sbs(rep)
    sbs = import_adsb("\n".join(lines), "sbs", bbox=LONDON_40KM)
    rows = ["timestamp,icao24,callsign,latitude,longitude,altitude"]
    rows += [
        f"{_iso(r['timestamp'] / 1000, 'pandas')},{r['icao24']},{r['callsign']},"
        f"{r['latitude']},{r['longitude']},{r['altitude']}"
        for r in recs
    ]
    iso = import_adsb("\n".join(rows), "csv", bbox=LONDON_40KM)
    for other in (sbs, iso):
        assert not other.skipped
        assert [e["uid"] for e in other.entries] == [e["uid"] for e in ref.entries]
        for a, b in zip(other.entries, ref.entries, strict=True):
            assert a["times"] == b["times"] and a["startTime"] == b["startTime"]
            for p, q in zip(a["waypoints"], b["waypoints"], strict=True):
                # SBS carries 5 decimals of a degree (about 1 m) and whole feet.
                assert p["lng"] == pytest.approx(q["lng"], abs=2e-5)
                assert p["lat"] == pytest.approx(q["lat"], abs=2e-5)
                assert p["alt"] == pytest.approx(q["alt"], abs=0.5)
