#!/usr/bin/env python3
"""Hostile inputs against `phitrace info` (import and build, no render) and
one `render`: each must end with a clear error naming the problem, never a
panic or an abort, in bounded time and memory. Prints a Markdown table:
input, exit status, seconds, peak resident memory (MiB, from the kernel's
rusage of the child), and the first line of the error.

    python3 benches/scripts/hostile_inputs.py [path/to/phitrace]

Needs only Python 3; it writes its inputs into a temporary folder.
"""
import os
import struct
import subprocess
import sys
import tempfile
import time
import zlib

BIN = sys.argv[1] if len(sys.argv) > 1 else "target/release/phitrace"


def png(width, height, idat):
    def chunk(kind, data):
        c = struct.pack(">I", len(data)) + kind + data
        return c + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def zlib_bomb(rows, row_bytes):
    """A zlib stream of `rows` PNG rows of zeros, made without holding them."""
    c = zlib.compressobj(9)
    row = b"\x00" * (row_bytes + 1)
    out = [c.compress(row) for _ in range(rows)]
    out.append(c.flush())
    return b"".join(out)


def gltf_with_texture(folder, name, image):
    """A one-triangle glTF whose material's base colour is `image`."""
    with open(os.path.join(folder, name + ".png"), "wb") as f:
        f.write(image)
    buf = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<6f", 0, 0, 1, 0, 0, 1)
    with open(os.path.join(folder, name + ".bin"), "wb") as f:
        f.write(buf)
    doc = (
        '{"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],'
        '"meshes":[{"primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"material":0}]}],'
        '"materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0}}}],'
        '"textures":[{"source":0}],"images":[{"uri":"%s.png"}],'
        '"buffers":[{"uri":"%s.bin","byteLength":60}],'
        '"bufferViews":[{"buffer":0,"byteLength":36},{"buffer":0,"byteOffset":36,"byteLength":24}],'
        '"accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]},'
        '{"bufferView":1,"componentType":5126,"count":3,"type":"VEC2"}]}' % (name, name)
    )
    path = os.path.join(folder, name + ".gltf")
    with open(path, "w") as f:
        f.write(doc)
    return path


def cases(d):
    def link(name):
        p = os.path.join(d, name)
        os.symlink("/dev/zero", p)
        return p

    yield "a .glb that is /dev/zero", ["info", link("zero.glb")]
    yield "a .obj that is /dev/zero", ["info", link("zero.obj")]
    yield "a .toml that is /dev/zero", ["info", link("zero.toml")]
    yield "an --env .hdr that is /dev/zero", ["info", "builtin:cornell", "--env", link("zero.hdr")]
    fifo = os.path.join(d, "pipe.glb")
    os.mkfifo(fifo)
    yield "a .glb that is a pipe", ["info", fifo]
    header = png(100000, 100000, zlib.compress(b"\x00" * 100))
    yield "a PNG texture whose header claims 100000 x 100000", ["info", gltf_with_texture(d, "claim", header)]
    bomb = png(30000, 30000, zlib_bomb(30000, 30000 * 4))
    yield "a real 30000 x 30000 zlib PNG bomb (%.1f MB)" % (len(bomb) / 1e6), ["info", gltf_with_texture(d, "bomb", bomb)]
    hdr = os.path.join(d, "claim.hdr")
    with open(hdr, "wb") as f:
        f.write(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n" + b"\x02\x02\x00\x10" * 16)
    yield "an HDR whose header claims 100000 x 100000", ["info", "builtin:cornell", "--env", hdr]
    same = os.path.join(d, "same.obj")
    with open(same, "w") as f:
        f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 20000)
    yield "an OBJ of 20,000 identical faces", ["info", same]
    ngon = os.path.join(d, "ngon.obj")
    with open(ngon, "w") as f:
        import math

        n = 80000
        f.write("".join("v %f %f 0\n" % (math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)) for i in range(n)))
        f.write("f " + " ".join(str(i + 1) for i in range(n)) + "\n")
    yield "an OBJ face with 80,000 corners", ["info", ngon]
    line = os.path.join(d, "line.obj")
    with open(line, "w") as f:
        f.write("v 0 0 0\nv " + "1" * (256 << 20) + " 0 0\n")
    yield "an OBJ with a 256 MiB line", ["info", line]
    yield "--res 16384x16384 with mic:64", ["render", "builtin:cornell", "--res", "16384x16384", "--device", "mic:64", "-o", os.path.join(d, "x.exr")]
    yield "--coprocessor-threads 100000", ["render", "builtin:cornell", "--device", "mic", "--coprocessor-threads", "100000", "-o", os.path.join(d, "x.exr")]


# The peak memory is the program's own as GNU time measures it: time is a
# small process of its own between this one and the program, so the pages a
# fork of this (Python) process shares do not count.
TIME = "/usr/bin/time" if os.path.exists("/usr/bin/time") else None


def run(args):
    """Run the program; its exit status, seconds, peak resident MiB and stderr."""
    started = time.monotonic()
    command = ([TIME, "-f", "PEAK-KIB %M"] if TIME else []) + [BIN] + args
    p = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = b""
    deadline = started + 120
    os.set_blocking(p.stderr.fileno(), False)
    while True:
        chunk = p.stderr.read()
        if chunk:
            err += chunk
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.kill()
        time.sleep(0.01)
    rest = p.stderr.read()
    err += rest or b""
    p.returncode = os.waitstatus_to_exitcode(status)
    err = err.decode(errors="replace")
    peak = float("nan")
    if TIME:
        lines = err.rstrip("\n").split("\n")
        if lines and lines[-1].startswith("PEAK-KIB "):
            peak = int(lines.pop().split()[1]) / 1024
            lines = [l for l in lines if not l.startswith("Command exited with non-zero status")]
        err = "\n".join(lines)
    return p.returncode, time.monotonic() - started, peak, err


def main():
    print("| input | exit | seconds | peak MiB | message |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for label, args in cases(d):
            status, seconds, peak, err = run(args)
            lines = [l for l in err.splitlines() if "error" in l or "panicked" in l]
            message = (lines[0] if lines else "").replace("|", "\\|").replace(d, "DIR")[:160]
            print("| %s | %s | %.2f | %.0f | %s |" % (label, status, seconds, peak, message), flush=True)


if __name__ == "__main__":
    main()
