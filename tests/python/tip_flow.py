"""Independent check of tracked spike tips against the fluid under them.

Usage: tip_flow.py RUN.mcap T0 T1 [PARTICLES.mcap]
Reads /spikes/tips (foxglove.PointCloud: x, y, z, id, height, age,
velocity_x/y/z, spacing) and /sph/particles (positions and velocities) of
the frames between T0 and T1 (s); PARTICLES.mcap, when given, supplies the
particles (a replay that recorded only the tips). For each tip, the fluid
velocity is the (1 - r²/R²)² weighted mean of the particles within
R = 2 mm at the same frame. Prints JSON: tip and fluid mean velocity
(m/s, over every tip of every frame), their ratio along x, and counts.
"""

import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

R = 0.002


def clouds(path, topic):
    factory = DecoderFactory()
    out = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[topic]):
            pc = factory.decoder_for(channel.message_encoding, schema)(message.data)
            names = [fl.name for fl in pc.fields]
            if any(fl.type != 7 for fl in pc.fields) or pc.point_stride != 4 * len(names):
                sys.exit(f"{path}: {topic} is not packed float32 fields")
            a = np.frombuffer(pc.data, dtype="<f4").reshape(-1, len(names))
            out[message.log_time] = {n: a[:, i] for i, n in enumerate(names)}
    return out


def main(path, t0, t1, particles_path=None):
    tips = clouds(path, "/spikes/tips")
    parts = clouds(particles_path or path, "/sph/particles")
    tip_v, fluid_v, frames = [], [], 0
    for t in sorted(tips):
        if not (t0 <= t / 1e9 <= t1) or t not in parts:
            continue
        frames += 1
        tp, pp = tips[t], parts[t]
        P = np.stack([pp["x"], pp["y"], pp["z"]], 1)
        V = np.stack([pp["velocity_x"], pp["velocity_y"], pp["velocity_z"]], 1)
        for k in range(len(tp["id"])):
            x = np.array([tp["x"][k], tp["y"][k], tp["z"][k]])
            d2 = ((P - x) ** 2).sum(1)
            near = d2 < R * R
            if not near.any():
                continue
            w = (1 - d2[near] / (R * R)) ** 2
            fluid_v.append((V[near] * w[:, None]).sum(0) / w.sum())
            tip_v.append([tp["velocity_x"][k], tp["velocity_y"][k], tp["velocity_z"][k]])
    if not tip_v:
        sys.exit(f"{path}: no tips over fluid between {t0} and {t1} s")
    tv, fv = np.mean(tip_v, 0), np.mean(fluid_v, 0)
    print(json.dumps({
        "frames": frames,
        "tips": len(tip_v),
        "tip_velocity": tv.tolist(),
        "fluid_velocity": fv.tolist(),
        "ratio_x": float(tv[0] / fv[0]),
    }))


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), *sys.argv[4:5])
