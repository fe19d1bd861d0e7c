/* The per-participant trial order of perceptual.trials, in the browser.
 *
 * A port of perceptual.trials.participant_seed and plan_trials: the same protocol seed and
 * participant code give the same list as the Python planner, because the random numbers are
 * numpy's own: SeedSequence -> PCG64 -> Generator.permutation (Fisher-Yates with numpy's masked
 * rejection sampling, random_interval). tests/perceptual/test_web_plan.py checks it against numpy.
 */
(function (root) {
  "use strict";
  const M32 = 0xffffffffn;
  const M64 = (1n << 64n) - 1n;
  const M128 = (1n << 128n) - 1n;
  const mul32 = (a, b) => Math.imul(a, b) >>> 0;

  // numpy.random.SeedSequence: entropy -> pool of 4 uint32 -> generate_state.
  function seedSequenceState(entropyInt, nWords64) {
    const INIT_A = 0x43b0d7e5, MULT_A = 0x931e8875, INIT_B = 0x8b51f9dd, MULT_B = 0x58f38ded;
    const MIX_MULT_L = 0xca01f9dd, MIX_MULT_R = 0x4973f715, XSHIFT = 16;
    const entropy = [];
    let x = BigInt(entropyInt);
    if (x === 0n) entropy.push(0);
    while (x > 0n) { entropy.push(Number(x & M32)); x >>= 32n; }
    let hashConst = INIT_A;
    const hashmix = (value) => {
      value = (value ^ hashConst) >>> 0;
      hashConst = mul32(hashConst, MULT_A);
      value = mul32(value, hashConst);
      return (value ^ (value >>> XSHIFT)) >>> 0;
    };
    const mix = (a, b) => {
      let r = (mul32(MIX_MULT_L, a) - mul32(MIX_MULT_R, b)) >>> 0;
      return (r ^ (r >>> XSHIFT)) >>> 0;
    };
    const pool = [0, 0, 0, 0];
    for (let i = 0; i < 4; i++) pool[i] = hashmix(i < entropy.length ? entropy[i] : 0);
    for (let s = 0; s < 4; s++)
      for (let d = 0; d < 4; d++) if (s !== d) pool[d] = mix(pool[d], hashmix(pool[s]));
    for (let s = 4; s < entropy.length; s++)
      for (let d = 0; d < 4; d++) pool[d] = mix(pool[d], hashmix(entropy[s]));
    let hc = INIT_B;
    const words = [];
    for (let i = 0; i < 2 * nWords64; i++) {
      let v = (pool[i % 4] ^ hc) >>> 0;
      hc = mul32(hc, MULT_B);
      v = mul32(v, hc);
      words.push((v ^ (v >>> XSHIFT)) >>> 0);
    }
    const out = [];
    for (let i = 0; i < nWords64; i++)
      out.push((BigInt(words[2 * i + 1]) << 32n) | BigInt(words[2 * i]));
    return out;
  }

  // numpy's PCG64 (XSL-RR 128/64) seeded from a SeedSequence, as numpy.random.default_rng(seed).
  class PCG64 {
    constructor(seed) {
      const v = seedSequenceState(seed, 4);
      const initstate = (v[0] << 64n) | v[1];
      const initseq = (v[2] << 64n) | v[3];
      this.mult = (2549297995355413924n << 64n) | 4865540595714422341n;
      this.state = 0n;
      this.inc = ((initseq << 1n) | 1n) & M128;
      this.step();
      this.state = (this.state + initstate) & M128;
      this.step();
      this.hasUint32 = false;
      this.uinteger = 0;
    }
    step() { this.state = (this.state * this.mult + this.inc) & M128; }
    next64() {
      this.step();
      const s = this.state;
      const value = ((s >> 64n) ^ s) & M64;
      const rot = s >> 122n;
      return ((value >> rot) | (value << ((64n - rot) & 63n))) & M64;
    }
    next32() {
      if (this.hasUint32) { this.hasUint32 = false; return this.uinteger; }
      const n = this.next64();
      this.hasUint32 = true;
      this.uinteger = Number(n >> 32n);
      return Number(n & M32);
    }
    // numpy's random_interval(max): a value in [0, max] by masked rejection.
    interval(max) {
      if (max === 0) return 0;
      let mask = max;
      mask |= mask >>> 1; mask |= mask >>> 2; mask |= mask >>> 4;
      mask |= mask >>> 8; mask |= mask >>> 16;
      let value;
      do { value = (this.next32() & mask) >>> 0; } while (value > max);
      return value;
    }
    // Generator.permutation(n)
    permutation(n) {
      const a = Array.from({ length: n }, (_, i) => i);
      for (let i = n - 1; i >= 1; i--) {
        const j = this.interval(i);
        const t = a[j]; a[j] = a[i]; a[i] = t;
      }
      return a;
    }
  }

  async function sha256(bytes) {
    const c = root.crypto && root.crypto.subtle ? root.crypto : require("crypto").webcrypto;
    return new Uint8Array(await c.subtle.digest("SHA-256", bytes));
  }

  // perceptual.trials.participant_seed: sha256(f"{seed}\0{participant}")[:8] big-endian >> 1.
  async function participantSeed(seed, participant) {
    const bytes = new TextEncoder().encode(String(seed) + "\u0000" + participant);
    const d = await sha256(bytes);
    let v = 0n;
    for (let i = 0; i < 8; i++) v = (v << 8n) | BigInt(d[i]);
    return v >> 1n;
  }

  const snrKey = (s) => (s === null || s === undefined ? Infinity : Number(s));

  // perceptual.trials.plan_trials
  function planTrials({ clips, seed, randomisation = "full", repetitions = 1,
                        practiceTrials = 0, breakEvery = 0 }) {
    const main = clips.filter((c) => c.role === "main");
    const practice = clips.filter((c) => c.role === "practice");
    if (!main.length) throw new Error("the stimulus set has no main clips");
    if (practiceTrials && !practice.length) throw new Error("no practice clips");
    const rng = new PCG64(seed);
    let chosen = [];
    while (chosen.length < practiceTrials)
      chosen = chosen.concat(rng.permutation(practice.length).map((i) => practice[i]));
    chosen = chosen.slice(0, practiceTrials);
    const items = [];
    for (let rep = 0; rep < repetitions; rep++) for (const c of main) items.push([c, rep]);
    let ordered = [];
    if (randomisation === "full") {
      ordered = rng.permutation(items.length).map((i) => [items[i][0], items[i][1], 1]);
    } else {
      const snrs = [...new Set(items.map((it) => snrKey(it[0].snr_db)))].sort((a, b) => a - b);
      const blockOrder = rng.permutation(snrs.length).map((i) => snrs[i]);
      blockOrder.forEach((snr, b) => {
        const inBlock = items.filter((it) => snrKey(it[0].snr_db) === snr);
        for (const i of rng.permutation(inBlock.length))
          ordered.push([inBlock[i][0], inBlock[i][1], b + 1]);
      });
    }
    const trials = [];
    const make = (clip, role, mainIndex, block, rep, brk) => ({
      index: trials.length, role, main_index: mainIndex, block, repetition: rep,
      stimulus_id: clip.id, stimulus_file: clip.file, condition: clip.condition,
      snr_db: clip.snr_db, label: clip.label, token: clip.token, break_before: brk,
    });
    for (const c of chosen) trials.push(make(c, "practice", null, 0, 0, false));
    let prev = null;
    ordered.forEach(([clip, rep, block], m) => {
      const due = m > 0 && ((breakEvery && m % breakEvery === 0) || (prev !== null && block !== prev));
      trials.push(make(clip, "main", m, block, rep, Boolean(due)));
      prev = block;
    });
    return trials;
  }

  async function planSession(protocol, clips, participant) {
    return planTrials({
      clips, seed: await participantSeed(protocol.seed, participant),
      randomisation: protocol.randomisation, repetitions: protocol.repetitions,
      practiceTrials: protocol.practice_trials, breakEvery: protocol.break_every,
    });
  }

  const api = { seedSequenceState, PCG64, participantSeed, planTrials, planSession };
  root.AvheadPlan = api;
  if (typeof module !== "undefined" && module.exports) module.exports = api;
})(typeof globalThis !== "undefined" ? globalThis : this);
