"""Live loop: streaming frames through the chip and the ROI pipeline, with recording.

- `capture`: the capture thread and its bounded drop-oldest queue;
- `loop`: `run_live`, the streaming loop and its stop handling;
- `output`, `overlay`, `recorder`, `display`: the annotated frame, MP4 + JSONL + summary, window;
- `accounting`: per-stage times, latency, fps and the summary figures;
- `step`: what the loop needs from one pipeline step (`StepView`);
- `timed_chip`: the timing proxy in front of any chip backend;
- `runner`: one run from names (source spec, chip URL, engine, task), as `neuroflow-hil demo`
  and `scripts/bench_live.py` use it.
"""
