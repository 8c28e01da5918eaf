"""Opens rerun's web viewer at URL in headless Chromium (the system's, driven by playwright),
waits until the recording has rendered, and saves a screenshot to OUT.png.

Usage: python3 screenshot.py URL OUT.png [SECONDS]

Rendered: two screenshots a few seconds apart that are equal and show the recording's
panels (the viewer's welcome page, or a page still loading, changes or stays blank). The
screenshot is of what a person would see; the test that calls this reads it.
"""
import hashlib
import os
import sys
import time

from playwright.sync_api import sync_playwright

url, out = sys.argv[1], sys.argv[2]
limit = float(sys.argv[3]) if len(sys.argv) > 3 else 90.0
chromium = os.environ.get("OBSLEARN_CHROMIUM", "/usr/bin/chromium")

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
    page.goto(url)
    started = time.time()
    # The viewer loads its wasm, connects, then receives the recording: let it settle.
    time.sleep(8)
    last = None
    while True:
        shot = page.screenshot()
        digest = hashlib.sha256(shot).hexdigest()
        if digest == last or time.time() - started > limit:
            break
        last = digest
        time.sleep(3)
    with open(out, "wb") as f:
        f.write(shot)
    browser.close()
