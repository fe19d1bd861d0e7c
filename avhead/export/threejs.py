"""Open a .glb in three.js in headless Chromium and take screenshots at animation times.

three.js comes from the npm registry (``package.json`` / ``package-lock.json`` at the top of
the repository; ``make node`` runs ``npm ci``); Chromium is Debian's ``chromium``. A small
page (:data:`VIEWER_HTML`) loads the file with three.js's ``GLTFLoader``, plays its first
animation with an ``AnimationMixer`` set to the requested time, renders with the file's camera
(or a frontal one fitted to the bounding box), and writes what three.js read (morph target
names and influences, clip duration) and the canvas (``toDataURL``, PNG) into the page, which
``chromium --dump-dom`` returns once the page is done.
Everything is served from 127.0.0.1 by a throw-away HTTP server in a temporary folder.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import html
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
from http.server import SimpleHTTPRequestHandler
from pathlib import Path

from avhead._atomic import atomic_path
from avhead.errors import ConfigError, RenderError

__all__ = ["VIEWER_HTML", "find_three", "view_glb"]

VIEWER_HTML = """<!doctype html>
<html><head><meta charset="utf-8"><style>html,body{margin:0;background:#808080}</style>
<script type="importmap">
{"imports": {"three": "./three/build/three.module.js", "three/addons/": "./three/examples/jsm/"}}
</script></head>
<body><pre id="status">loading</pre><pre id="image"></pre>
<script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
const q = new URLSearchParams(location.search);
const t = parseFloat(q.get('t') || '0');
const W = parseInt(q.get('w') || '640'), H = parseInt(q.get('h') || '480');
const status = document.getElementById('status');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.setSize(W, H);
renderer.domElement.style.position = 'absolute';
renderer.domElement.style.left = '0'; renderer.domElement.style.top = '0';
document.body.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x808080);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 1.2));
new GLTFLoader().load(q.get('glb'), (gltf) => {
  scene.add(gltf.scene);
  let camera = gltf.cameras.length ? gltf.cameras[0] : null;
  if (camera) { camera.aspect = W / H; camera.updateProjectionMatrix(); }
  else {
    const box = new THREE.Box3().setFromObject(gltf.scene);
    const c = box.getCenter(new THREE.Vector3()), s = box.getSize(new THREE.Vector3());
    camera = new THREE.PerspectiveCamera(20, W / H, s.z * 0.01, s.z * 100);
    camera.position.set(c.x, c.y, c.z + 0.5 * s.y / Math.tan(Math.PI / 18) + s.z);
    camera.lookAt(c);
  }
  const key = new THREE.DirectionalLight(0xffffff, 1.6);
  camera.add(key); key.position.set(0.3, 0.4, 0); key.target.position.set(0, 0, -1);
  camera.add(key.target); scene.add(camera);
  const mixer = new THREE.AnimationMixer(gltf.scene);
  for (const clip of gltf.animations) mixer.clipAction(clip).play();
  mixer.setTime(t);
  const morphs = [];
  gltf.scene.traverse((o) => {
    if (o.isMesh && o.morphTargetInfluences) morphs.push({
      name: o.name, targets: Object.keys(o.morphTargetDictionary),
      influences: Array.from(o.morphTargetInfluences) });
  });
  renderer.render(scene, camera);
  document.getElementById('image').textContent = renderer.domElement.toDataURL('image/png');
  status.textContent = 'READY ' + JSON.stringify({
    time: t, clips: gltf.animations.map((c) => ({ name: c.name, duration: c.duration,
    tracks: c.tracks.length })), morphs: morphs });
}, undefined, (e) => { status.textContent = 'ERROR ' + e; });
</script></body></html>
"""


def find_three(three_dir: str | os.PathLike | None = None) -> Path:
    """three.js's package folder.

    The first of ``three_dir``, ``$AVHEAD_THREE`` and the repository's ``node_modules/three``
    (installed by ``npm ci``) that holds ``build/three.module.js``.

    Parameters
    ----------
    three_dir : str or os.PathLike, optional
        An explicit three.js package folder.

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    ConfigError
        If three.js is not installed.
    """
    candidates = [three_dir, os.environ.get("AVHEAD_THREE")]
    candidates.append(Path(__file__).resolve().parents[2] / "node_modules" / "three")
    for c in candidates:
        if c and (Path(c) / "build" / "three.module.js").is_file():
            return Path(c)
    raise ConfigError(
        "three.js is not installed: run 'npm ci' (or 'make node') at the top of the repository, "
        "or set AVHEAD_THREE to a folder holding three's build/three.module.js"
    )


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@contextlib.contextmanager
def _serve(folder: Path):
    from http.server import ThreadingHTTPServer

    handler = functools.partial(_Quiet, directory=str(folder))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def _chromium(binary: str | None) -> str:
    for name in [binary, os.environ.get("AVHEAD_CHROMIUM"), "chromium", "chromium-browser"]:
        if name and shutil.which(name):
            return shutil.which(name)
    raise ConfigError(
        "Chromium is not installed (Debian package 'chromium'; or set AVHEAD_CHROMIUM)"
    )


def view_glb(
    glb,
    times,
    *,
    screenshots=None,
    size=(640, 480),
    three_dir=None,
    chromium: str | None = None,
    timeout: float = 120.0,
    retries: int = 3,
) -> list[dict]:
    """Open ``glb`` in three.js at each of ``times`` and report what three.js read.

    Optionally writes a PNG screenshot per time (headless Chromium).

    Parameters
    ----------
    glb : str or Path
        The glTF file.
    times : sequence of float
        Animation times, in seconds.
    screenshots : sequence of str or Path, optional
        One PNG path per time.
    size : (width, height)
        Viewport size, in pixels; default 640x480.
    three_dir : str or os.PathLike, optional
        three.js's package folder (see :func:`find_three`).
    chromium : str, optional
        The Chromium executable; default ``$AVHEAD_CHROMIUM``, ``chromium`` or
        ``chromium-browser``.
    timeout : float
        Seconds allowed for each Chromium run; default 120.
    retries : int
        Extra attempts when the page is still loading; default 3.

    Returns
    -------
    list of dict
        Per time: ``{"time", "clips", "morphs": [{"name", "targets", "influences"}]}``.

    Raises
    ------
    ConfigError
        If the file, three.js or Chromium is missing, or ``screenshots`` does not match
        ``times``.
    RenderError
        If Chromium fails or three.js does not render the file.
    """
    glb = Path(glb)
    if not glb.is_file():
        raise ConfigError(f"{glb}: no such glTF file")
    times = [float(t) for t in times]
    if screenshots is not None and len(screenshots) != len(times):
        raise ConfigError(f"expected {len(times)} screenshot paths, got {len(screenshots)}")
    three = find_three(three_dir)
    exe = _chromium(chromium)
    width, height = int(size[0]), int(size[1])
    results = []
    with tempfile.TemporaryDirectory(prefix="avhead-three-") as tmp:
        folder = Path(tmp)
        (folder / "three").symlink_to(three, target_is_directory=True)
        (folder / "viewer.html").write_text(VIEWER_HTML, encoding="utf-8")
        shutil.copyfile(glb, folder / "model.glb")
        flags = [
            "--headless=new", "--no-sandbox", "--disable-gpu-sandbox", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio",
            f"--user-data-dir={folder / 'profile'}", "--virtual-time-budget=60000",
            f"--window-size={width},{height}",
        ]  # fmt: skip
        with _serve(folder) as url:
            for i, t in enumerate(times):
                page = f"{url}/viewer.html?glb=model.glb&t={t}&w={width}&h={height}"
                # virtual time may run out before an (off-thread) texture decode finishes on a
                # busy machine: the page then still says "loading"; try again
                for _attempt in range(retries + 1):
                    dom = _run([exe, *flags, "--dump-dom", page], timeout)
                    m = re.search(r'<pre id="status">(.*?)</pre>', dom, flags=re.DOTALL)
                    text = html.unescape(m.group(1)) if m else ""
                    if not text.startswith("loading"):
                        break
                if not text.startswith("READY "):
                    raise RenderError(
                        f"three.js did not render {glb.name} at t={t}: "
                        f"{text.strip()[:300] or 'no status (the page did not run)'}"
                    )
                results.append(json.loads(text[len("READY ") :]))
                if screenshots is not None:
                    # the canvas as three.js drew it (toDataURL), read from the same page
                    m = re.search(r'<pre id="image">data:image/png;base64,([^<]*)</pre>', dom)
                    if not m:
                        raise RenderError(f"three.js returned no image of {glb.name} at t={t}")
                    out = Path(screenshots[i])
                    out.parent.mkdir(parents=True, exist_ok=True)
                    with atomic_path(out, suffix=".png") as tmp_png:
                        Path(tmp_png).write_bytes(base64.b64decode(m.group(1)))
    return results


def _run(cmd: list[str], timeout: float) -> str:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        raise RenderError(f"chromium did not finish within {timeout:g} s") from exc
    if done.returncode != 0:
        raise RenderError(f"chromium failed (exit {done.returncode}): {done.stderr.strip()[-300:]}")
    return done.stdout
