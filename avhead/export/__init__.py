"""Animation out to the ecosystem: ARKit weights (Live Link Face CSV, JSON), animated glTF
binaries with morph targets, and three.js screenshots of them (see docs/export.md).

* :mod:`avhead.export.livelink` - the Live Link Face CSV and the JSON of ARKit weights;
* :mod:`avhead.export.gltf` - writing and reading .glb files with morph targets and a weight
  animation;
* :mod:`avhead.export.talk` - everything ``avhead animate ... --export`` writes;
* :mod:`avhead.export.threejs` - opening a .glb in three.js in headless Chromium.
"""
