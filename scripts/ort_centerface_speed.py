#!/usr/bin/env python3
"""How long one CenterFace search takes through ONNX Runtime, the counterpart of
`examples/centerface_speed.rs` (OpenCV), for `docs/profile.md`'s levers. A measurement, not a test.

    python3 -m pip install --target /tmp/ortpy onnxruntime onnx
    PYTHONPATH=/tmp/ortpy python3 scripts/ort_centerface_speed.py models/centerface.onnx

The model declares a fixed 10x3x32x32 input, which ONNX Runtime enforces (OpenCV does not), so a
copy with symbolic batch, height and width (and the outputs' likewise) is made in memory first.
Prints the CPU time of the process (ONNX Runtime's worker threads included) and the wall time.
"""
import sys
import time

import numpy as np
import onnx
import onnxruntime as ort


def dynamic(path):
    m = onnx.load(path)
    for value, names in [(m.graph.input[0], ("n", "h", "w"))] + [
        (o, ("n", "h4", "w4")) for o in m.graph.output
    ]:
        dims = value.type.tensor_type.shape.dim
        for k, name in zip((0, 2, 3), names):
            dims[k].ClearField("dim_value")
            dims[k].dim_param = name
    return m.SerializeToString()


def main():
    model = dynamic(sys.argv[1] if len(sys.argv) > 1 else "models/centerface.onnx")
    for threads in (1, 2):
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        s = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
        for w, h in ((544, 320), (768, 448)):
            x = np.random.default_rng(1).integers(0, 255, (1, 3, h, w)).astype(np.float32)
            s.run(None, {"input.1": x})
            cpu, wall = [], []
            for _ in range(10):
                c0, t0 = time.process_time(), time.perf_counter()
                s.run(None, {"input.1": x})
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - t0)
            print(
                f"ONNX Runtime {ort.__version__}, {threads} thread(s), {w}x{h}: "
                f"CPU median {1e3 * np.median(cpu):.1f} ms, wall median {1e3 * np.median(wall):.1f} ms"
            )


if __name__ == "__main__":
    main()
