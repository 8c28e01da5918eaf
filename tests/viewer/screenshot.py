"""Opens rerun's web viewer at URL in headless Chromium (the system's, driven by playwright),
waits until the recording has rendered, and saves a screenshot to OUT.png.

Usage: python3 screenshot.py URL OUT.png SECONDS [WORD ...]

Rendered: the WORDs (the recording's view names) are read on the screenshot by tesseract,
and two screenshots a few seconds apart are equal. Equal screenshots alone do not do: a
viewer that has connected but not yet received the recording shows the same empty panels
for as long as it waits. After SECONDS the last screenshot is saved as it is; the test that
calls this reads it and says what is missing.
"""
import hashlib
import os
import subprocess
import sys
import tempfile
import time

from playwright.sync_api import sync_playwright

url, out = sys.argv[1], sys.argv[2]
limit = float(sys.argv[3])
words = [w.lower() for w in sys.argv[4:]]
chromium = os.environ.get("OBSLEARN_CHROMIUM", "/usr/bin/chromium")


def words_read(png):
    """Whether every WORD is read on the screenshot."""
    with tempfile.NamedTemporaryFile(suffix=".png") as f:
        f.write(png)
        f.flush()
        text = subprocess.run(
            ["tesseract", f.name, "-"], capture_output=True, text=True, check=True
        ).stdout.lower()
    return all(w in text for w in words)


with sync_playwright() as p:
    browser = p.chromium.launch(
        executable_path=chromium,
        headless=True,
        args=[
            "--no-sandbox",
            # WebGL in software, as on a machine without a GPU.
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            # This machine's network is closed: no background connections.
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
        ],
    )
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    # Generous limits: a loaded CI machine renders WebGL in software slowly.
    page.set_default_timeout(180_000)
    started = time.time()
    page.goto(url)
    # The viewer loads its wasm, connects, then receives the recording.
    time.sleep(5)
    last = None
    while True:
        shot = page.screenshot()
        digest = hashlib.sha256(shot).hexdigest()
        if (digest == last and words_read(shot)) or time.time() - started > limit:
            break
        last = digest
        time.sleep(3)
    print(f"screenshot after {time.time() - started:.0f} s", file=sys.stderr)
    with open(out, "wb") as f:
        f.write(shot)
    browser.close()
