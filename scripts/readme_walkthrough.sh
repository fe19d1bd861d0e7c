#!/usr/bin/env bash
# Run the README's "Your own study, step by step" commands exactly as written, with GRID s1
# clips standing in for a lab's recordings: 40 sentences as the training recordings and 27 letter
# words, renamed after the paper's CV syllables (ba_01.mp4 ...), as the syllable recordings (what
# they say does not match their names; this checks the commands, not a result).
#
#   AVHEAD_DATA=../shared/data bash scripts/readme_walkthrough.sh [WORKDIR]
#
# Needs the virtual environment of `make venv`, or AVHEAD_VENV=DIR: another environment with
# avhead installed (the packaging test installs the wheel into a fresh one and runs this there).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=${1:-$(mktemp -d)}
export PATH="${AVHEAD_VENV:-$repo/.venv}/bin:$PATH"
: "${AVHEAD_DATA:?set AVHEAD_DATA to the reference data folder}"
mkdir -p "$work" && cd "$work"
echo "walkthrough in $work"

# The stand-in recordings.
mkdir -p recordings/sentences recordings/syllables study
clips=("$AVHEAD_DATA"/grid/s1/video/*.mpg)
cp "${clips[@]:0:40}" recordings/sentences/
python - "$AVHEAD_DATA" <<'EOF'
import sys
from pathlib import Path

from avhead.corpus.grid import list_grid_clips
from avhead.video import read_clip, write_video

clips = list_grid_clips(Path(sys.argv[1]) / "grid")[100:127]
labels = [c + v for c in ("b", "d", "f", "k", "m", "p", "s", "t", "sh") for v in "aiu"]
for label, clip in zip(labels, clips, strict=True):
    word = clip.word_at("letter")
    av = read_clip(clip.video)
    first, last = int(word.start * av.fps) - 3, int(word.end * av.fps) + 3
    rate = av.sample_rate
    audio = av.audio[int(first / av.fps * rate):int(last / av.fps * rate)]
    write_video(f"recordings/syllables/{label}_01.mp4", av.frames[first:last], fps=av.fps,
                audio=audio, sample_rate=rate)
EOF
cp "$AVHEAD_DATA/heads/lee-perry-smith/LeePerrySmith.glb" my-head.glb
python -c "
import soundfile as sf
from avhead.features import load_audio
y, sr = load_audio('$AVHEAD_DATA/grid/s1/video/pwij2n.mpg')
sf.write('speech.wav', y, sr)"

set -x
# 2. corpus
avhead corpus build videos recordings/sentences -o study/corpus
avhead corpus info study/corpus
# 3. model
avhead train --corpus study/corpus --states 28 --mixtures 5 --context 3 -o study/talker.avhmm
avhead evaluate --model study/talker.avhmm --corpus study/corpus
avhead report model --model study/talker.avhmm --corpus study/corpus -o study/model-report
# 4. head (the README's `avhead fit` opens the window; --auto is the same without it)
avhead fit my-head.glb --auto -o study/my-head.calibration.json
avhead animate speech.wav --model study/talker.avhmm --head my-head.glb \
    --calibration study/my-head.calibration.json -o study/talk.mp4
# 5. protocol
avhead protocol new terissi2011 -o study/test.toml
sed -i 's|^path = "../recordings/terissi2011"|path = "../recordings/syllables"|; s|^path = "../models/terissi2011.avhmm"|path = "talker.avhmm"|' study/test.toml
avhead protocol check study/test.toml
# 6. stimuli
avhead stimuli build study/test.toml -o study/stimuli
avhead stimuli verify study/stimuli
# 7. participants: the GUI needs a person; simulated ones go through the same logic and store
QT_QPA_PLATFORM=offscreen timeout 20 avhead experiment run study/stimuli -o study/gui.sqlite \
    || [ $? -eq 124 ]   # the window opened and waited for the experimenter
avhead experiment simulate study/stimuli --participants 4 -o study/responses.sqlite
# 8. report
avhead report responses study/responses.sqlite --manifest study/stimuli -o study/report
set +x
echo "walkthrough OK in $work"
