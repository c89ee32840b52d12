"""onnxruntime on FastDepth, one thread, for comparison with `cargo bench --bench inference`.
pip install onnxruntime onnx numpy; run after `rpg360 setup`."""
import os, time
import numpy as np, onnx, onnxruntime as ort

path = os.environ.get("RPG360_MODEL_DIR", os.path.expanduser("~/.cache/rpg360/models")) + "/fastdepth.onnx"
for size in (224, 256):
    m = onnx.load(path)
    for t in list(m.graph.input) + list(m.graph.output):
        if t.name in ("0", "350"):
            d = t.type.tensor_type.shape.dim
            d[2].dim_value = size
            d[3].dim_value = size
    del m.graph.value_info[:]
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    s = ort.InferenceSession(m.SerializeToString(), so)
    x = np.random.rand(1, 3, size, size).astype(np.float32)
    s.run(None, {"0": x})
    times = []
    for _ in range(30):
        t = time.perf_counter()
        s.run(None, {"0": x})
        times.append((time.perf_counter() - t) * 1e3)
    print(f"onnxruntime {ort.__version__}, 1 thread, {size}x{size}: {np.median(times):.1f} ms / face")
