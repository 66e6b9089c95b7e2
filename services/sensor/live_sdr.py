"""A live SDR as an IQ source, when its Python binding is installed (neither is a dependency of rssiloc):
`--sdr rtlsdr` (pyrtlsdr: `pip install pyrtlsdr`) or `--sdr soapy` (SoapySDR's Python module, from the system's
SoapySDR packages). A reader thread pulls complex samples scaled to full scale = 1 (both bindings do) into a
bounded queue; `poll` turns them into channel power like an IQ pipe. Samples the loop could not take in time are
dropped and counted (`sdr_overruns`), never queued without bound.
"""

from __future__ import annotations

import importlib.util
import logging
import queue
import threading
from typing import Any

import numpy as np

from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.sensor.iq import ChannelPower
from rssiloc.services.sensor.sources import Now, Reading, power_readings

log = logging.getLogger("rssiloc.sensor.sdr")
DRIVERS = {"rtlsdr": "rtlsdr", "soapy": "SoapySDR"}  # --sdr -> the module it needs
CHUNK = 1 << 18  # samples per read: ~0.1 s at 2.4 MS/s
QUEUE = 32  # chunks buffered (~3 s at 2.4 MS/s)


def available(driver: str) -> bool:
    return importlib.util.find_spec(DRIVERS[driver]) is not None


class LiveSdrSource:
    live = True

    def __init__(self, driver: str, power: ChannelPower, gain_db: float | None, counters: Counters) -> None:
        self.power, self.counters = power, counters
        self.q: queue.Queue[np.ndarray] = queue.Queue(QUEUE)
        self.stop = threading.Event()
        self.period_ns = round(power.fft_size * power.blocks_per_reading / power.sample_rate_hz * 1e9)
        read = self._open_rtlsdr(gain_db) if driver == "rtlsdr" else self._open_soapy(gain_db)
        self.thread = threading.Thread(target=self._run, args=(read,), name="sdr", daemon=True)
        self.thread.start()

    def _open_rtlsdr(self, gain_db: float | None) -> Any:
        from rtlsdr import RtlSdr

        sdr = RtlSdr()
        sdr.sample_rate, sdr.center_freq = self.power.sample_rate_hz, self.power.center_hz
        sdr.gain = "auto" if gain_db is None else gain_db
        self._close = sdr.close
        return lambda: np.asarray(sdr.read_samples(CHUNK), dtype=np.complex64)

    def _open_soapy(self, gain_db: float | None) -> Any:
        import SoapySDR

        dev = SoapySDR.Device({"driver": "rtlsdr"})
        dev.setSampleRate(SoapySDR.SOAPY_SDR_RX, 0, self.power.sample_rate_hz)
        dev.setFrequency(SoapySDR.SOAPY_SDR_RX, 0, self.power.center_hz)
        if gain_db is None:
            dev.setGainMode(SoapySDR.SOAPY_SDR_RX, 0, True)
        else:
            dev.setGain(SoapySDR.SOAPY_SDR_RX, 0, gain_db)
        stream = dev.setupStream(SoapySDR.SOAPY_SDR_RX, SoapySDR.SOAPY_SDR_CF32)
        dev.activateStream(stream)
        buf = np.empty(CHUNK, np.complex64)

        def read() -> np.ndarray:
            sr = dev.readStream(stream, [buf], CHUNK)
            return buf[: max(0, sr.ret)].copy()

        def close() -> None:
            dev.deactivateStream(stream)
            dev.closeStream(stream)

        self._close = close
        return read

    def _run(self, read: Any) -> None:
        while not self.stop.is_set():
            try:
                x = read()
            except Exception as exc:  # the dongle went away: say so and stop reading
                log.error("SDR read failed: %s", exc)
                self.counters.add("sdr_errors")
                return
            try:
                self.q.put_nowait(x)
            except queue.Full:
                self.counters.add("sdr_overruns")

    def fileno(self) -> int | None:
        return None

    def poll(self, now: Now) -> list[Reading]:
        out: list[Reading] = []
        while True:
            try:
                x = self.q.get_nowait()
            except queue.Empty:
                return out
            t_ns = now() - self.period_ns // 2
            for row in self.power.feed(x):
                out += power_readings(t_ns, self.power.bands, row.tolist(), self.counters)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self._close()
