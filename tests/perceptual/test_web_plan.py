"""The browser's trial planner (perceptual/web/assets/plan.js) gives perceptual.trials' lists.

plan.js re-implements numpy's SeedSequence, PCG64 and Generator.permutation; run under node, it
must give exactly the lists :func:`perceptual.trials.plan_session` plans, for both
randomisations, practice reuse and breaks, for many participant codes.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from types import SimpleNamespace

import pytest

from perceptual.trials import ClipSpec, participant_seed, plan_session
from perceptual.web.site import ASSETS

NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")

SCRIPT = """
const P = require(process.argv[2]);
let input = "";
process.stdin.on("data", (d) => { input += d; });
process.stdin.on("end", async () => {
  const job = JSON.parse(input);
  const out = {};
  for (const code of job.codes) {
    const plan = await P.planSession(job.protocol, job.clips, code);
    out[code] = { seed: String(await P.participantSeed(job.protocol.seed, code)),
                  trials: plan.map((t) => [t.stimulus_id, t.role, t.main_index, t.block,
                                           t.repetition, t.break_before]) };
  }
  process.stdout.write(JSON.stringify(out));
});
"""


def _clips(n_labels=7, snrs=(-5.0, -10.0, -15.0), n_practice=3):
    clips = [
        ClipSpec(f"m{l}{s:g}", f"clips/m{l}{s:g}.mp4", "main", "natural", s, f"l{l}", "t")
        for l in range(n_labels)
        for s in snrs
    ]
    clips += [
        ClipSpec(f"p{i}", f"clips/p{i}.mp4", "practice", "natural", 0.0, "l0", "t")
        for i in range(n_practice)
    ]
    return clips


@pytest.mark.parametrize(
    ("randomisation", "repetitions", "practice", "every"),
    [
        ("full", 1, 0, 0),
        ("full", 2, 5, 7),
        ("blocked_by_snr", 1, 2, 4),
        ("blocked_by_snr", 3, 1, 0),
    ],
)
def test_plan_js_matches_numpy(tmp_path, randomisation, repetitions, practice, every):
    protocol = SimpleNamespace(seed=1025, randomisation=randomisation, repetitions=repetitions,
                               practice_trials=practice, break_every=every)  # fmt: skip
    clips = _clips()
    codes = ["P-7K3QXM", "P07", "a", "sim-000", "X" * 32, "K3X9QH", "p.1_2-3"]
    job = {
        "protocol": {"seed": 1025, "randomisation": randomisation, "repetitions": repetitions,
                     "practice_trials": practice, "break_every": every},
        "clips": [{"id": c.id, "file": c.file, "role": c.role, "snr_db": c.snr_db} for c in clips],
        "codes": codes,
    }  # fmt: skip
    script = tmp_path / "run.js"
    script.write_text(SCRIPT)
    out = subprocess.run(
        [NODE, str(script), str(ASSETS / "plan.js")], input=json.dumps(job), capture_output=True,
        text=True, check=True, timeout=60,
    )  # fmt: skip
    result = json.loads(out.stdout)
    for code in codes:
        expected = plan_session(protocol, clips, code)
        assert int(result[code]["seed"]) == participant_seed(1025, code)
        got = [tuple(t) for t in result[code]["trials"]]
        want = [(t.stimulus_id, t.role, t.main_index, t.block, t.repetition, t.break_before)
                for t in expected]  # fmt: skip
        assert got == want, code
