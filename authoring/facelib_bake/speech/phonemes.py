"""Phonemes with start times and durations, and the audio, from espeak-ng's library.

espeak-ng (Debian `espeak-ng`, `libespeak-ng1`) is driven through ctypes in synchronous mode
with phoneme events on: each event carries the phoneme's mnemonic and its time in ms within
the generated audio, and the callback receives the 22050 Hz mono samples. A phoneme lasts
until the next event. The events carry no stress, so the same text is also translated with
espeak_TextToPhonemes (phonemes separated by '|', stress marks ' primary and , secondary
before the vowel they stress) and the two phoneme sequences are aligned (difflib).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import difflib
import threading
import wave
from dataclasses import dataclass

import numpy as np

from ..errors import FaceLibError

AUDIO_OUTPUT_SYNCHRONOUS = 2
POS_CHARACTER = 1
espeakCHARS_UTF8 = 1
espeakINITIALIZE_PHONEME_EVENTS = 0x0001
espeakINITIALIZE_DONT_EXIT = 0x8000
EVENT_WORD, EVENT_END, EVENT_MSG_TERMINATED, EVENT_PHONEME = 1, 5, 6, 7
espeakRATE, espeakPITCH = 1, 3
SAMPLE_RATE_DEFAULT = 22050


class _Id(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _Id)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass
class Phoneme:
    symbol: str        # espeak mnemonic ("p", "aI", "_:" for a pause)
    start: float       # seconds
    duration: float    # seconds
    stress: int = 0    # 2 primary, 1 secondary, 0 none (vowels)
    word: int = -1     # index of the word it belongs to


@dataclass
class Speech:
    phonemes: list[Phoneme]
    samples: np.ndarray    # int16 mono
    rate: int              # samples per second

    @property
    def duration(self) -> float:
        return len(self.samples) / self.rate

    def write_wav(self, path) -> None:
        with wave.open(str(path), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(self.rate)
            w.writeframes(self.samples.astype("<i2").tobytes())


_lock = threading.Lock()   # the library has one global state
_lib = None


def _library():
    global _lib
    if _lib is None:
        name = ctypes.util.find_library("espeak-ng") or "libespeak-ng.so.1"
        try:
            lib = ctypes.CDLL(name)
        except OSError as e:
            raise FaceLibError(f"espeak-ng's library ({name}) cannot be loaded ({e}); install the Debian packages "
                               "espeak-ng and libespeak-ng-dev (scripts/install-deps.sh)", "speech.no_espeak") from e
        lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
        lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
        lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                     ctypes.c_uint, ctypes.POINTER(ctypes.c_uint), ctypes.c_void_p]
        lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        lib.espeak_TextToPhonemes.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_int, ctypes.c_int]
        lib.espeak_TextToPhonemes.restype = ctypes.c_char_p
        rate = lib.espeak_Initialize(AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                     espeakINITIALIZE_PHONEME_EVENTS | espeakINITIALIZE_DONT_EXIT)
        if rate <= 0:
            raise FaceLibError("espeak-ng failed to initialise (no voice data? install espeak-ng-data)",
                               "speech.no_espeak")
        lib._facelib_rate = rate
        _lib = lib
    return _lib


def synthesize(text: str, voice: str = "en-us", rate_wpm: int = 160, pitch: int = 50) -> Speech:
    """Speak `text`: phonemes (mnemonic, start, duration, stress) and the audio.

    espeak-ng keeps state from one utterance to the next (the same text a second time in one
    process comes out a few samples longer), and it cannot be re-initialised after
    espeak_Terminate, so each utterance runs in a fresh process: the same text, voice and
    rate always give the same phonemes and samples."""
    if not text.strip():
        raise FaceLibError("nothing to say: the text is empty", "speech.empty")
    if not 80 <= rate_wpm <= 450:
        raise FaceLibError(f"--rate {rate_wpm}: espeak-ng speaks 80..450 words per minute", "speech.rate")
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as ex:
        kind, *rest = ex.submit(_synthesize_in_child, text, voice, rate_wpm, pitch).result()
    if kind == "error":
        raise FaceLibError(rest[0], rest[1])
    events, raw, sr, stressed = rest
    samples = np.frombuffer(raw, dtype=np.int16).copy()
    phonemes = _phonemes(events, 1000.0 * len(samples) / sr)
    _apply_stress(phonemes, stressed)
    return Speech(phonemes, samples, sr)


def _synthesize_in_child(text, voice, rate_wpm, pitch):
    try:
        return ("ok",) + _synthesize_here(text, voice, rate_wpm, pitch)
    except FaceLibError as e:
        return ("error", str(e), e.code)


def _synthesize_here(text: str, voice: str, rate_wpm: int, pitch: int):
    """(phoneme events, int16 sample bytes, sample rate, stressed sequence) from this process's espeak-ng."""
    with _lock:
        lib = _library()
        if lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise FaceLibError(f"espeak-ng has no voice '{voice}' (try en-us, en, de, fr; `espeak-ng --voices`)",
                               "speech.voice")
        lib.espeak_SetParameter(espeakRATE, int(rate_wpm), 0)
        lib.espeak_SetParameter(espeakPITCH, int(pitch), 0)
        chunks: list[np.ndarray] = []
        events: list[tuple[int, str, int]] = []   # (ms, symbol, word index)
        word = [-1]

        def on_synth(wav, n, ev):
            if n > 0 and wav:
                chunks.append(np.ctypeslib.as_array(wav, shape=(n,)).copy())
            i = 0
            while ev[i].type != 0:
                e = ev[i]
                if e.type == EVENT_WORD:
                    word[0] += 1
                elif e.type == EVENT_PHONEME:
                    sym = bytes(e.id.string).split(b"\0")[0].decode("utf-8", "replace")
                    events.append((e.audio_position, sym, word[0]))
                i += 1
            return 0

        cb = _CALLBACK(on_synth)   # kept alive for the call
        lib.espeak_SetSynthCallback(cb)
        data = text.encode("utf-8")
        err = lib.espeak_Synth(data, len(data) + 1, 0, POS_CHARACTER, 0, espeakCHARS_UTF8, None, None)
        lib.espeak_Synchronize()
        if err != 0:
            raise FaceLibError(f"espeak-ng could not synthesise the text (error {err})", "speech.synth")
        sr = lib._facelib_rate
        stressed = _stressed_sequence(lib, data)
    samples = np.concatenate(chunks) if chunks else np.zeros(0, np.int16)
    return events, samples.astype(np.int16).tobytes(), sr, stressed


def _stressed_sequence(lib, data: bytes) -> list[tuple[str, int]]:
    """(phoneme, stress) in text order from espeak_TextToPhonemes, clause by clause."""
    buf = ctypes.create_string_buffer(data)
    ptr = ctypes.c_void_p(ctypes.addressof(buf))
    out: list[tuple[str, int]] = []
    while ptr.value:
        res = lib.espeak_TextToPhonemes(ctypes.byref(ptr), espeakCHARS_UTF8, ord("|") << 8)
        for word in (res or b"").decode("utf-8", "replace").split():
            for tok in word.split("|"):
                stress = 2 if "'" in tok else 1 if "," in tok else 0
                tok = tok.replace("'", "").replace(",", "")
                if tok:
                    out.append((tok, stress))
    return out


def _apply_stress(phonemes: list[Phoneme], stressed: list[tuple[str, int]]) -> None:
    a = [p.symbol for p in phonemes]
    b = [s for s, _ in stressed]
    for blk in difflib.SequenceMatcher(None, a, b, autojunk=False).get_matching_blocks():
        for k in range(blk.size):
            if _is_vowel(a[blk.a + k]):
                phonemes[blk.a + k].stress = stressed[blk.b + k][1]


def _phonemes(events, total_ms) -> list[Phoneme]:
    out: list[Phoneme] = []
    for k, (ms, sym, word) in enumerate(events):
        end = events[k + 1][0] if k + 1 < len(events) else total_ms
        if sym:
            out.append(Phoneme(sym, ms / 1000.0, max(0.0, (end - ms) / 1000.0), 0, word))
    return out


_VOWEL_START = set("aeiouAEIOU@03V&")


def _is_vowel(sym: str) -> bool:
    return bool(sym) and sym[0] in _VOWEL_START
