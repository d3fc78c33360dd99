"""Opens a report's index.html in a real headless Chromium (Debian's
chromium-headless-shell) through the DevTools protocol and prints, as JSON:
whether the page loaded, how many images it has and which failed to load,
every console error, log error and uncaught exception, and the page title.
With a second argument, also saves a screenshot of the top of the page
(1280x900) there as PNG.

    python browser_check.py OUT/index.html [SCREENSHOT.png]
"""

import base64
import json
import re
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from websockets.sync.client import connect

CHROMIUM = "chromium-headless-shell"


def main():
    page = Path(sys.argv[1]).resolve()
    shot = Path(sys.argv[2]) if len(sys.argv) > 2 else None
    profile = tempfile.mkdtemp(prefix="plannable-chromium-")
    browser = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-port=0",
         f"--user-data-dir={profile}", "--window-size=1280,900", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        port = None
        deadline = time.time() + 30
        while port is None and time.time() < deadline:
            line = browser.stderr.readline()
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                port = int(m.group(1))
        if port is None:
            raise SystemExit("chromium printed no DevTools address")
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        with connect(ws_url, max_size=None) as ws:
            ids = iter(range(1, 10**9))
            events = []

            def call(method, **params):
                mid = next(ids)
                ws.send(json.dumps({"id": mid, "method": method, "params": params}))
                while True:
                    msg = json.loads(ws.recv(timeout=60))
                    if msg.get("id") == mid:
                        if "error" in msg:
                            raise SystemExit(f"{method}: {msg['error']}")
                        return msg.get("result", {})
                    events.append(msg)

            for domain in ("Page", "Runtime", "Log"):
                call(f"{domain}.enable")
            call("Page.navigate", url=page.as_uri())
            loaded = False
            deadline = time.time() + 60
            while not loaded and time.time() < deadline:
                msg = json.loads(ws.recv(timeout=60))
                events.append(msg)
                loaded = msg.get("method") == "Page.loadEventFired"
            state = call("Runtime.evaluate", returnByValue=True, expression="""({
                title: document.title,
                images: document.images.length,
                broken: Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src')),
                tables: document.querySelectorAll('table').length,
                pre: document.querySelectorAll('pre').length,
                headings: Array.from(document.querySelectorAll('h2')).map(h => h.textContent)
            })""")["result"]["value"]
            errors = []
            for e in events:
                method, params = e.get("method"), e.get("params", {})
                if method == "Runtime.consoleAPICalled" and params.get("type") == "error":
                    errors.append("console: " + " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", [])))
                elif method == "Runtime.exceptionThrown":
                    errors.append("exception: " + params["exceptionDetails"].get("text", ""))
                elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                    errors.append("log: " + params["entry"].get("text", "") + " " + params["entry"].get("url", ""))
            if shot is not None:
                data = call("Page.captureScreenshot", format="png",
                            clip={"x": 0, "y": 0, "width": 1280, "height": 900, "scale": 1})["data"]
                shot.write_bytes(base64.b64decode(data))
        print(json.dumps({"loaded": loaded, "errors": errors, **state}))
    finally:
        browser.kill()
        browser.wait()


if __name__ == "__main__":
    main()
