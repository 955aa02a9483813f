"""mavdeploy: command latency (policy output -> RC override received by the vehicle) and override rate.

    python bench/bench_deploy.py                       # 200 interleaved trials per path, 5 s at each rate
    python bench/bench_deploy.py --trials 500 --rates 10,20,50 --seconds 10

Everything runs in one process over real UDP on 127.0.0.1: the simulated vehicle on a thread in real
time (it wakes on each datagram), the deploy link and pilot on others. Latency is from the call that
hands over the policy's output to the vehicle's parse of the override carrying it, each trial
matched by a distinct roll PWM, for three paths interleaved trial by trial (so a busy host affects
all alike):

- ``raw``: pymavlink's ``rc_channels_override_send`` on a bare connection (the baseline);
- ``link``: ``ChannelMap`` -> PWM -> ``VehicleLink.send_override`` (locks, the 18-channel fields);
- ``pilot@R``: ``Pilot.command`` at a random phase of the ``R`` Hz loop; the next tick sends it, so
  about half a period is added by design.

Rates: the pilot at each ``--rates`` value for ``--seconds`` (the policy commanding at 8 Hz),
overrides received per second (first to last receipt), and what a tight ``send_override`` loop
delivers (the simulator's thread, not the link, is then the bottleneck). Medians and 95th percentiles are printed
with the
ratio to the raw baseline.
"""

from __future__ import annotations

import argparse
import random
import socket
import statistics
import threading
import time

from mavdeploy import ChannelMap, Pilot, PilotConfig, VehicleLink
from mavdeploy.mavlink import mavutil
from mavdeploy.sim import SimVehicle


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Receipts:
    """Wall time at which the vehicle parsed an override with a given RC1 value."""

    def __init__(self, sim: SimVehicle):
        self.cond = threading.Condition()
        self.times: dict[int, float] = {}
        self.count = 0
        self.stamps: list[float] = []
        sim.on_override = self._on

    def _on(self, msg, t):
        with self.cond:
            self.count += 1
            self.stamps.append(t)
            self.times.setdefault(msg.chan1_raw, t)
            self.cond.notify_all()

    def wait(self, pwm: int, timeout=1.0) -> float | None:
        with self.cond:
            self.cond.wait_for(lambda: pwm in self.times, timeout)
            return self.times.pop(pwm, None)

    def clear(self):
        with self.cond:
            self.times.clear()


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--rates", default="10,20,50", help="pilot rates to measure, Hz")
    ap.add_argument("--seconds", type=float, default=5.0, help="duration of each rate measurement")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]

    port = _port()
    sim = SimVehicle("copter", f"udpin:127.0.0.1:{port}").start()
    rec = Receipts(sim)
    link = VehicleLink(f"udpout:127.0.0.1:{port}").connect(timeout=5)
    raw = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    cmap = ChannelMap.copter(slew=None)
    pilots = {r: Pilot(link, cmap, PilotConfig(rate_hz=r, perception_timeout=5.0)) for r in rates}
    rng = random.Random(0)
    lat: dict[str, list[float]] = {"raw": [], "link": [], **{f"pilot@{r:g}": [] for r in rates}}
    lost = dict.fromkeys(lat, 0)
    try:
        pwm_values = [1530 + i for i in range(360)]  # distinct RC1 values, each a trial's tag
        for i in range(args.trials):
            for path in rng.sample(list(lat), len(lat)):
                pwm = pwm_values[(i * len(lat) + list(lat).index(path)) % len(pwm_values)]
                stick = (pwm - 1500 - 20) / 380  # inverse of the copter map's RC1 (20 us deadzone)
                rec.clear()
                if path == "raw":
                    t0 = time.perf_counter()
                    raw.mav.rc_channels_override_send(1, 1, pwm, *([65535] * 17))
                elif path == "link":
                    t0 = time.perf_counter()
                    link.send_override(cmap.fields(cmap.target_pwm([stick, 0, 0, 0])))
                else:
                    pilot = pilots[float(path.split("@")[1])]
                    pilot.start()
                    time.sleep(rng.uniform(0.0, 1.0 / pilot.config.rate_hz) + 0.05)
                    t0 = time.perf_counter()
                    pilot.command([stick, 0, 0, 0])
                t1 = rec.wait(int(round(cmap.target_pwm([stick, 0, 0, 0])[1])) if path != "raw" else pwm)
                if path.startswith("pilot"):
                    pilot.stop()
                if t1 is None:
                    lost[path] += 1
                else:
                    lat[path].append((t1 - t0) * 1000)
        base = statistics.median(lat["raw"])
        print(f"command latency, {args.trials} interleaved trials per path (ms; shared host, one process)")
        print(f"{'path':<12}{'median':>9}{'p95':>9}{'max':>9}{'lost':>6}{'median/raw':>12}")
        for path, xs in lat.items():
            print(
                f"{path:<12}{statistics.median(xs):>9.3f}{_pct(xs, 0.95):>9.3f}{max(xs):>9.3f}{lost[path]:>6}"
                f"{statistics.median(xs) / base:>12.2f}"
            )

        print(f"\nsustained override rate ({args.seconds:g} s each)")
        print(f"{'requested Hz':<14}{'received Hz':>12}{'received/requested':>20}")
        for r, pilot in pilots.items():
            n0 = len(rec.stamps)
            pilot.command([0.1, 0, 0, 0])
            pilot.start()
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < args.seconds:  # the policy at 8 Hz, as in the thesis
                pilot.command([0.1, 0, 0, 0])
                time.sleep(0.125)
            pilot.stop()
            time.sleep(0.05)
            st = rec.stamps[n0:]  # first to last receipt: n - 1 intervals
            got = (len(st) - 1) / (st[-1] - st[0])
            print(f"{r:<14g}{got:>12.2f}{got / r:>20.3f}")
        n0, sent, t0 = rec.count, 0, time.perf_counter()
        fields = cmap.fields(cmap.neutral())
        while time.perf_counter() - t0 < 1.0:
            link.send_override(fields)
            sent += 1
        time.sleep(0.2)
        print(
            f"tight send_override loop: {sent} sent in 1 s, {rec.count - n0} received "
            f"({(rec.count - n0) / sent:.3f} delivered)"
        )
    finally:
        raw.close()
        link.close()
        sim.close()


if __name__ == "__main__":
    main()
