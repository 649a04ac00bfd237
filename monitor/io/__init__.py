"""Files: vibration recordings read from disk, and the MCAP recording (write, read, salvage).

* `readers` — a registry of readers by file extension (.wav .csv .npy .mat .mcap) → `Recording`; a new file
  format is one `register_reader` here;
* `recording` — MCAP: `Recorder` (segments, crash-safe flushes, retention, salvage after SIGKILL),
  `RecordingReader`, `load_signal`;
* `foxglove` — the Foxglove-native messages (protobuf waveform and envelope spectrum, their schemas) that
  the recorder writes (the waveform as the only copy of each raw block, its wire bytes rebuilt on reading)
  and the live view serves.

May import: `simulator`, `monitor.dsp` (the `Block` type) and the shared vocabulary at the top of `monitor`
(`keys`, `wire`). Never the gateway (a reader never imports the daemon), the analysis, the transports,
report or cli. Checked by tests/test_architecture.py.
"""
from monitor import lazy_exports

#: The names the room exports, by the module that defines them; each module is imported on first use.
EXPORTS = {
    "readers": ("READERS", "Recording", "read_manifest", "read_recording", "register_reader"),
    "foxglove": ("message_class", "spectrum_message", "waveform_message", "wire_payload"),
    "recording": ("Recorder", "RecordingError", "RecordingReader", "load_signal", "salvage_directory"),
}
__all__ = [name for names in EXPORTS.values() for name in names]
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
