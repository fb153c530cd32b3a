"""`gateway dashboard` in a real browser: headless Chromium (Selenium) loads the page while
`gateway demo` runs at 1 kHz, and the numbers it shows are checked against what a Python
eclipse-zenoh subscriber (peer mode, 127.0.0.1, scouting off) receives from the same demo: each
value shown is one the gateway published (the sample with the same `t_s`, to within 1e-12) and
a recent one; the rig selector lists the rig; both nodes show `running`. Saves a screenshot to
docs/dashboard.png and target/dashboard.png, and measures (prints, does not assert) the dashboard
process's CPU use and the delay from the frame on the bus to the number on the page.

Skipped when /usr/bin/chromium or /usr/bin/chromedriver is missing."""
import json
import os
import pathlib
import queue
import shutil
import signal
import socket
import statistics
import subprocess
import threading
import time

import pytest
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
GATEWAY = ROOT / "target" / "release" / "gateway"
CHROMIUM = pathlib.Path("/usr/bin/chromium")
CHROMEDRIVER = pathlib.Path("/usr/bin/chromedriver")
RIG = "pytest"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_tcp(port, timeout):
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def cpu_seconds(pid):
    """utime + stime of a process, s (/proc/<pid>/stat fields 14 and 15)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


class Recorder:
    """Every sample of the rig's plotted keys, as (arrival, key, JSON text); parsed on demand."""

    def __init__(self):
        self.lock = threading.Lock()
        self.samples = []

    def __call__(self, sample):
        with self.lock:
            self.samples.append((time.time(), str(sample.key_expr).removeprefix(f"ehps/{RIG}/"),
                                 sample.payload.to_string()))

    def by_key(self):
        with self.lock:
            samples = list(self.samples)
        seen = {}
        for _, key, text in samples:
            seen.setdefault(key, []).append(json.loads(text))
        return seen


# (page field, telemetry key, payload field): what the page shows and where it comes from
SHOWN = [
    ("x_m", "sensors", "x_m"),
    ("p1_pa", "sensors", "p1_pa"),
    ("p2_pa", "sensors", "p2_pa"),
    ("speed_rad_s", "command", "speed_rad_s"),
    ("error_m", "controller", "error_m"),
    ("x_ref_m", "controller", "x_ref_m"),
]

SNAPSHOT_JS = """
const e = window.ehps;
const text = (id) => document.getElementById(id).textContent;
return JSON.stringify({
  rig: e.rig, rigs: e.rigs, connected: e.connected, updates: e.updates, t: e.t,
  x_m: e.x_m, p1_pa: e.p1_pa, p2_pa: e.p2_pa, speed_rad_s: e.speed_rad_s, error_m: e.error_m,
  x_ref_m: e.x_ref_m, bus_load: e.bus_load, plant_state: e.plant_state,
  controller_state: e.controller_state, loss_rate: e.loss_rate, received: e.received, lost: e.lost,
  text: {x_m: text('x_m'), p1_pa: text('p1_pa'), speed_rad_s: text('speed_rad_s'),
         plant_state: text('plant_state'), controller_state: text('controller_state')},
  options: Array.from(document.querySelectorAll('#rig option')).map((o) => o.value),
});
"""


def test_the_dashboard_shows_what_zenoh_carries(tmp_path):
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        # CI installs both (.ci/run): there a missing browser is a failure, not a skip
        if os.environ.get("EHPS_REQUIRE_BROWSER"):
            pytest.fail("EHPS_REQUIRE_BROWSER is set but /usr/bin/chromium or /usr/bin/chromedriver is missing")
        pytest.skip("needs /usr/bin/chromium and /usr/bin/chromedriver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    started = time.time()
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,800",
                "--disable-extensions", "--no-first-run", "--disable-dev-shm-usage"]:
        options.add_argument(arg)
    # the browser first: it is the slowest to start
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.set_window_size(1200, 800)
    processes = []
    try:
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        env = {**os.environ, "RUST_LOG": "warn"}
        demo = subprocess.Popen(
            [str(GATEWAY), "demo", "--duration", "20", "--rig", RIG, "--listen", endpoint, "--out", str(tmp_path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        processes.append(demo)
        assert wait_tcp(port, 30), "the demo never listened"

        conf = zenoh.Config.from_json5(json.dumps({
            "mode": "peer", "connect": {"endpoints": [endpoint]}, "listen": {"endpoints": []},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
        recorder = Recorder()
        with zenoh.open(conf) as session:
            subscribers = [session.declare_subscriber(f"ehps/{RIG}/{key}", recorder)
                           for key in ["sensors", "command", "controller"]]

            http_port = free_port()
            dashboard = subprocess.Popen(
                [str(GATEWAY), "dashboard", "--connect", endpoint, "--http", f"127.0.0.1:{http_port}"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            processes.append(dashboard)
            lines = queue.Queue()
            threading.Thread(target=lambda: [lines.put(line) for line in dashboard.stdout], daemon=True).start()
            first = lines.get(timeout=20)
            assert first.startswith("dashboard: http://127.0.0.1:"), first
            url = first.split(": ", 1)[1].strip()
            assert url == f"http://127.0.0.1:{http_port}/"

            driver.get(url)
            # live data, both nodes running (the controller arms after the plant is ready)
            deadline = time.time() + 25
            shown = {}
            while time.time() < deadline:
                shown = json.loads(driver.execute_script(SNAPSHOT_JS))
                if (shown["x_m"] is not None and shown["speed_rad_s"] is not None and shown["error_m"] is not None
                        and shown["plant_state"] == "running" and shown["controller_state"] == "running"):
                    break
                time.sleep(0.2)
            assert shown.get("plant_state") == "running" and shown.get("controller_state") == "running", shown
            assert demo.poll() is None, "the demo ended before the page showed it running"

            # measured while the demo runs at 1 kHz and the page reads
            cpu0, wall0 = cpu_seconds(dashboard.pid), time.time()
            snapshots = []
            for _ in range(6):
                time.sleep(0.4)
                page = json.loads(driver.execute_script(SNAPSHOT_JS))
                newest = {}
                for arrival, key, text in list(recorder.samples)[-3000:]:
                    newest[key] = max(newest.get(key, 0.0), json.loads(text)["t_s"])
                snapshots.append((page, newest, time.time()))
            cpu = (cpu_seconds(dashboard.pid) - cpu0) / (time.time() - wall0)
            live = demo.poll() is None
            # the screenshot with the plots nearly full: 7 s of data, or the demo's end
            deadline = time.time() + 15
            while time.time() < deadline and demo.poll() is None:
                with recorder.lock:
                    times = [recorder.samples[0][0], recorder.samples[-1][0]] if recorder.samples else [0, 0]
                if times[1] - times[0] >= 7.0:
                    break
                time.sleep(0.1)
            driver.save_screenshot(str(tmp_path / "dashboard.png"))
            # the README's screenshot is replaced only when asked (UPDATE_SCREENSHOT=1)
            outs = [ROOT / "target" / "dashboard.png"]
            if os.environ.get("UPDATE_SCREENSHOT"):
                outs.append(ROOT / "docs" / "dashboard.png")
            for out in outs:
                out.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(tmp_path / "dashboard.png", out)

            # until the demo ends: the delays the page records over the whole run
            demo_out, demo_err = demo.communicate(timeout=60)
            delays = driver.execute_script("return window.ehps.delays_ms.slice()")
            final = json.loads(driver.execute_script(SNAPSHOT_JS))
            del subscribers
        assert demo.returncode == 0, demo_err[-2000:]

        seen = recorder.by_key()
        by_t = {key: {s["t_s"]: s for s in samples} for key, samples in seen.items()}
        assert len(seen.get("sensors", [])) > 500, {k: len(v) for k, v in seen.items()}
        exact, lags = {field: 0 for field, _, _ in SHOWN}, []
        for page, newest, _ in snapshots:
            assert page["rig"] == RIG and RIG in page["options"] and RIG in page["rigs"], page
            assert page["connected"] and page["plant_state"] == "running" == page["text"]["plant_state"], page
            for field, key, payload_field in SHOWN:
                t, v = page["t"][field], page[field]
                sample = by_t[key].get(t)
                if sample is not None:  # the Python subscriber may have missed that one sample
                    # to the last bit but one: the dashboard parses with serde_json's fast float
                    # parser (no `float_roundtrip`), which may be one ulp off
                    assert abs(sample[payload_field] - v) <= 1e-12 * max(1.0, abs(v)), (field, v, sample)
                    exact[field] += 1
                else:  # then it lies within what the neighbouring samples span
                    near = [s[payload_field] for s in seen[key] if abs(s["t_s"] - t) < 0.1]
                    assert near and min(near) - 1e-9 <= v <= max(near) + 1e-9, (field, v, t, near[:5])
            # recent: the page's sample is within a second of the newest Python had by then
            lags.append(newest["sensors"] - page["t"]["x_m"])
            assert lags[-1] < 1.0, (lags[-1], page["t"])
            # the text shown is the value, in the page's units
            assert abs(float(page["text"]["x_m"].split()[0]) - page["x_m"] * 1e3) < 6e-4, page["text"]
            assert abs(float(page["text"]["p1_pa"].split()[0]) - page["p1_pa"] * 1e-5) < 6e-3, page["text"]
            assert abs(float(page["text"]["speed_rad_s"].split()[0]) - page["speed_rad_s"]) < 6e-4, page["text"]
        assert all(n >= 1 for n in exact.values()), exact
        updates = [p["updates"] for p, _, _ in snapshots]
        assert updates == sorted(updates) and updates[-1] > updates[0], updates
        rate = (updates[-1] - updates[0]) / (snapshots[-1][2] - snapshots[0][2])
        assert rate <= 35, f"{rate:.1f} updates/s: the dashboard decimates to 30 Hz"
        assert 0.1 < final["bus_load"] < 0.35, final
        # the loss rate is what it measures (a loaded 2-vCPU machine loses a few per cent to Zenoh's
        # drop congestion control); it must be the page's own counts
        assert final["loss_rate"] is not None and 0 <= final["loss_rate"] < 0.5, final
        total = final["received"] + final["lost"]
        assert total > 1000 and abs(final["loss_rate"] - final["lost"] / total) < 1e-9, final
        assert len(delays) > 50, len(delays)

        p50, p95 = statistics.median(delays), percentile(delays, 0.95)
        print(f"\ndashboard: {cpu * 100:.1f} % of one core over {snapshots[-1][2] - wall0:.1f} s"
              f" with the demo at 1 kHz{'' if live else ' (the demo ended during the measurement)'}")
        print(f"dashboard: frame on the bus -> number on the page: p50 {p50:.1f} ms, p95 {p95:.1f} ms,"
              f" max {max(delays):.1f} ms over {len(delays)} updates")
        print(f"dashboard: {rate:.1f} updates/s shown,"
              f" page behind Python's newest sample by {statistics.median(lags) * 1e3:.1f} ms (median);"
              f" exact matches {exact}; loss rate shown {final['loss_rate'] * 100:.3f} %"
              f" ({final['lost']} of {final['received'] + final['lost']})")
        print(f"dashboard: test took {time.time() - started:.1f} s")
    finally:
        driver.quit()
        for p in reversed(processes):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
