"""The estimate for stock ground stations (services/ingest/gcs_report.py): encoded with the project's dialect and
decoded by stock pymavlink's `common` dialect, as QGroundControl and Mission Planner receive it."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as stock

from rssiloc.schemas.messages import Estimate
from rssiloc.services.ingest.gcs_report import ICAO_BASE, EstimateReport, status_text
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

NS = 1_000_000_000


def est(t_s: float, channel: int = 0, lat: float = 35.72806709, site: str = "onboard") -> Estimate:
    return Estimate(t_ns=int(1.7e18) + int(t_s * NS), vehicle="v1", channel=channel, site=site, method="ml", lat=lat,
                    lon=-78.69730398, n_samples=200, radius95_m=23.4)


def test_at_most_one_report_per_channel_per_interval() -> None:
    rep = EstimateReport()
    assert len(rep.on_estimate(est(0.0))) == 2
    assert rep.on_estimate(est(4.9)) == []
    assert len(rep.on_estimate(est(3.0, channel=1))) == 2  # another channel is its own
    assert len(rep.on_estimate(est(5.0))) == 2
    assert EstimateReport(site="gcs").on_estimate(est(0.0)) == []  # another site's estimate


def test_stock_pymavlink_decodes_what_a_gcs_receives() -> None:
    ours = mavlink_dialect.load().MAVLink(None, srcSystem=255, srcComponent=190)
    theirs = stock.MAVLink(None)
    got = []
    for name, fields in EstimateReport().on_estimate(est(0.0, channel=3)):
        msg = getattr(ours, f"{name.lower()}_encode")(**fields)
        got.append(theirs.decode(bytearray(msg.pack(ours))))
    text, adsb = got
    assert text.get_type() == "STATUSTEXT" and text.severity == 5
    assert text.text == "RSSI ch3 35.728067,-78.697304 r95 23m" == status_text(est(0.0, channel=3))
    assert adsb.get_type() == "ADSB_VEHICLE" and adsb.ICAO_address == ICAO_BASE + 3 and adsb.callsign == "RSSI3"
    assert (adsb.lat, adsb.lon) == (round(35.72806709e7), round(-78.69730398e7))
    assert adsb.flags & 1 and adsb.emitter_type == 19
