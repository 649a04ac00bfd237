"""The service and the analysis: dsp/, diagnosis, transports, recording, alerts, daemon, CLI.

Kept import-free on purpose: `models` imports `monitor.dsp`, which runs this file first, and the rest of
`monitor` sits above `models` in the import direction (DESIGN.md).
"""
