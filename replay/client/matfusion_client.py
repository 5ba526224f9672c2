#!/usr/bin/env python3
"""A producer for `matfusion live`, in the wire format v1 of docs/wire.md.

Python 3.8+, standard library only. The protocol core is the `Client` class; the CLI
below it streams a "raw dump" folder (docs/wire.md, "Raw dumps") or sends three bad
frames to show how the server rejects them:

    python3 matfusion_client.py send-raw DIR --to 127.0.0.1:7878 [--mode live|lossless]
    python3 matfusion_client.py bad-frames --to 127.0.0.1:7878

Both print a JSON report on stdout and exit 0 when the server ended the stream with a
Bye of status 0; otherwise they exit non-zero with a message on stderr.
"""

import argparse
import json
import math
import os
import socket
import struct
import sys
import threading
import time

# ---------------------------------------------------------------------------------------
# Protocol core.

MAGIC, VERSION = b"MFLV", 1
HELLO, FRAME, END, WELCOME, FRAME_REPLY, BYE = 1, 2, 3, 17, 18, 19
PREFIX = struct.Struct("<4sHHIQ")  # magic, version, kind, header_len, payload_len: 20 bytes
SMALL = struct.Struct("<II")  # Hello / Welcome / Bye header: status or mode, reserved
REPLY = struct.Struct("<QII")  # FrameReply header: frame_index, status, reserved
# frame_index, timestamp, 16 pose entries, fx, fy, cx, cy, width, height, pixel format,
# depth format, 6 reserved bytes: 192 bytes.
FRAME_HEADER = struct.Struct("<Qd16d4dIIBB6x")
assert PREFIX.size == 20 and FRAME_HEADER.size == 192 and REPLY.size == 16
MODES = {"live": 0, "lossless": 1}
PIXEL_FORMATS = {"rgb_f16": (1, 6), "rgb_f32": (2, 12), "rgb8_srgb": (3, 3)}  # code, bytes/pixel
DEPTH_FORMATS = {"none": (0, 0), "f32_m": (1, 4), "u16_mm": (2, 2)}
REPLY_STATUS = {0: "queued", 1: "dropped", 2: "rejected"}
MAX_TEXT = 64 * 1024


class WireError(Exception):
    """The server refused the stream, closed it, or the connection broke."""


def message(kind, header=b"", payload=b""):
    return PREFIX.pack(MAGIC, VERSION, kind, len(header), len(payload)) + header + payload


class Client:
    """One producer connection: connect(), hello(mode), send_frame(...) per frame, end().

    A background thread reads the server's replies, so that sending never waits on them;
    it counts queued / dropped / rejected frames and keeps each rejection's reason."""

    def __init__(self, host, port, timeout=120.0):
        self.addr, self.timeout = (host, int(port)), timeout
        self.sock = None
        self.queued = self.dropped = self.rejected = 0
        self.reasons = []  # {"index", "status", "reason"} of every frame not queued
        self.welcome = None  # the server's Welcome text
        self.bye = None  # (status, text) once the server's Bye has arrived
        self.error = None  # why the reader stopped without a Bye
        self._lock, self._done = threading.Lock(), threading.Event()
        self._reader = None

    def connect(self):
        self.sock = socket.create_connection(self.addr, timeout=self.timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self

    def _recv_exact(self, n, patient=False):
        buf = bytearray()
        while len(buf) < n:
            try:
                chunk = self.sock.recv(n - len(buf))
            except socket.timeout:
                if patient and not self._done.is_set():
                    continue  # replies wait on a slow pipeline: keep listening until closed
                raise
            if not chunk:
                raise EOFError("connection closed" + (" inside a message" if buf else ""))
            buf += chunk
        return bytes(buf)

    def _read_message(self, patient=False):
        magic, version, kind, hlen, plen = PREFIX.unpack(self._recv_exact(PREFIX.size, patient))
        if magic != MAGIC or version != VERSION:
            raise WireError("bad reply prefix %r version %d" % (magic, version))
        if hlen > 192 or plen > MAX_TEXT:
            raise WireError("reply of kind %d announces %d+%d bytes" % (kind, hlen, plen))
        head = self._recv_exact(hlen, patient)
        return kind, head, self._recv_exact(plen, patient).decode("utf-8", "replace")

    def hello(self, mode="lossless", name="matfusion_client.py"):
        """Sends the Hello and waits for the Welcome; raises WireError if refused."""
        self.sock.sendall(message(HELLO, SMALL.pack(MODES[mode], 0), name.encode("utf-8")))
        kind, head, text = self._read_message()
        if kind != WELCOME or SMALL.unpack(head)[0] != 0:
            raise WireError("stream refused: " + text)
        self.welcome = text
        self._reader = threading.Thread(target=self._read_replies, name="replies", daemon=True)
        self._reader.start()
        return text

    def _read_replies(self):
        try:
            while True:
                kind, head, text = self._read_message(patient=True)
                if kind == FRAME_REPLY:
                    index, status, _ = REPLY.unpack(head)
                    with self._lock:
                        name = REPLY_STATUS.get(status, "status %d" % status)
                        if status == 0:
                            self.queued += 1
                        elif status == 1:
                            self.dropped += 1
                        else:
                            self.rejected += 1
                        if status != 0:
                            self.reasons.append({"index": index, "status": name, "reason": text})
                elif kind == BYE:
                    self.bye = (SMALL.unpack(head)[0], text)
                    return
        except (OSError, EOFError, WireError, struct.error) as e:
            self.error = "%s before Bye" % e
        finally:
            self._done.set()

    def _broken(self, what, e):
        self._done.wait(2.0)  # the server may have said why it closed
        if self.bye is not None:
            return WireError("%s: server closed the stream (Bye %d): %s" % (what, self.bye[0], self.bye[1]))
        return WireError("%s: %s" % (what, e))

    def send_frame(self, index, timestamp, pose4x4, fx, fy, cx, cy, width, height, pixel_format, pixels_bytes,
                   depth_bytes=None, depth_format="none", check=True):
        """Sends one Frame. pose4x4: camera-to-world, 16 numbers row-major or 4 rows of 4.
        pixel_format / depth_format: a name of PIXEL_FORMATS / DEPTH_FORMATS or a raw code.
        check=False sends sizes and formats as given (to test the server's rejections)."""
        pose = [float(v) for row in pose4x4 for v in (row if isinstance(row, (list, tuple)) else [row])]
        pf = PIXEL_FORMATS[pixel_format][0] if isinstance(pixel_format, str) else int(pixel_format)
        depth_bytes = depth_bytes or b""
        if depth_bytes and depth_format == "none":
            depth_format = "f32_m"
        df = DEPTH_FORMATS[depth_format][0] if isinstance(depth_format, str) else int(depth_format)
        if check:
            bpp = {c: n for c, n in PIXEL_FORMATS.values()}.get(pf)
            dbpp = {c: n for c, n in DEPTH_FORMATS.values()}.get(df)
            if bpp is None or dbpp is None:
                raise ValueError("frame %d: unknown pixel format %r or depth format %r" % (index, pf, df))
            need, dneed = width * height * bpp, width * height * dbpp
            if len(pose) != 16 or len(pixels_bytes) != need or len(depth_bytes) != dneed:
                raise ValueError("frame %d: pose of %d numbers, %d colour bytes (need %d), %d depth bytes (need %d)"
                                 % (index, len(pose), len(pixels_bytes), need, len(depth_bytes), dneed))
        if self.bye is not None:
            raise self._broken("frame %d" % index, "stream already closed")
        header = FRAME_HEADER.pack(index, timestamp, *pose, fx, fy, cx, cy, width, height, pf, df)
        try:
            self.sock.sendall(PREFIX.pack(MAGIC, VERSION, FRAME, len(header), len(pixels_bytes) + len(depth_bytes)))
            self.sock.sendall(header)
            self.sock.sendall(pixels_bytes)
            if depth_bytes:
                self.sock.sendall(depth_bytes)
        except OSError as e:
            raise self._broken("sending frame %d" % index, e)

    def end(self, timeout=None):
        """Sends End and waits for the Bye: returns its summary (a dict), or raises
        WireError with the server's reason when the Bye's status is not 0."""
        try:
            self.sock.sendall(message(END))
        except OSError as e:
            raise self._broken("sending End", e)
        if not self._done.wait(self.timeout if timeout is None else timeout):
            raise WireError("no Bye within %.0f s" % (self.timeout if timeout is None else timeout))
        if self.bye is None:
            raise WireError(self.error or "connection closed before Bye")
        status, text = self.bye
        if status != 0:
            raise WireError("server ended the stream with Bye status %d: %s" % (status, text))
        return json.loads(text)

    def counts(self):
        with self._lock:
            return {"queued": self.queued, "dropped": self.dropped, "rejected": self.rejected,
                    "reasons": list(self.reasons)}

    def close(self):
        if self.sock is not None:
            self._done.set()
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()


# ---------------------------------------------------------------------------------------
# CLI.


def parse_addr(s):
    host, _, port = s.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError("expected HOST:PORT, got %r" % s)
    return host.strip("[]"), int(port)


def load_dump(folder):
    """Reads DIR/frames.json and checks every entry against its payload files."""
    with open(os.path.join(folder, "frames.json")) as f:
        frames = json.load(f)
    if not isinstance(frames, list):
        raise ValueError("frames.json: expected a list of frames")
    for k, fr in enumerate(frames):
        where = "frames.json entry %d" % k
        for key in ("index", "timestamp", "c2w", "fx", "fy", "cx", "cy", "width", "height", "format", "file"):
            if key not in fr:
                raise ValueError("%s: no %r" % (where, key))
        if fr["format"] not in PIXEL_FORMATS:
            raise ValueError("%s: format %r is none of %s" % (where, fr["format"], ", ".join(PIXEL_FORMATS)))
        if len(fr["c2w"]) != 16:
            raise ValueError("%s: c2w has %d numbers, not 16" % (where, len(fr["c2w"])))
        files = [(fr["file"], PIXEL_FORMATS[fr["format"]][1])]
        if fr.get("depth_file"):
            if fr.get("depth_format") not in ("f32_m", "u16_mm"):
                raise ValueError("%s: depth_format must be f32_m or u16_mm" % where)
            files.append((fr["depth_file"], DEPTH_FORMATS[fr["depth_format"]][1]))
        for name, bpp in files:
            size = os.path.getsize(os.path.join(folder, name))
            if size != fr["width"] * fr["height"] * bpp:
                raise ValueError("%s: %s has %d bytes, %dx%d needs %d"
                                 % (where, name, size, fr["width"], fr["height"], fr["width"] * fr["height"] * bpp))
    return frames


def read_bytes(folder, name):
    with open(os.path.join(folder, name), "rb") as f:
        return f.read()


def finish(client, sent, started):
    """Ends the stream and prints the report; returns the exit code."""
    report = {"sent": sent}
    try:
        summary, err = client.end(), None
    except WireError as e:
        summary, err = None, str(e)
    report.update(client.counts())
    report["bye_status"] = client.bye[0] if client.bye else None
    report["server"] = summary if summary is not None else (client.bye[1] if client.bye else None)
    report["seconds"] = round(time.monotonic() - started, 3)
    print(json.dumps(report, indent=2))
    if err:
        print("matfusion_client: " + err, file=sys.stderr)
        return 1
    return 0


def cmd_send_raw(a):
    frames = load_dump(a.dir)
    client = Client(*a.to, timeout=a.timeout).connect()
    try:
        print("matfusion_client: server says " + client.hello(a.mode, a.name), file=sys.stderr)
        started, sent = time.monotonic(), 0
        for fr in frames:
            if a.realtime:
                due = started + fr["timestamp"] - frames[0]["timestamp"]
                time.sleep(max(0.0, due - time.monotonic()))
            depth = read_bytes(a.dir, fr["depth_file"]) if fr.get("depth_file") else None
            client.send_frame(fr["index"], fr["timestamp"], fr["c2w"], fr["fx"], fr["fy"], fr["cx"], fr["cy"],
                              fr["width"], fr["height"], fr["format"], read_bytes(a.dir, fr["file"]),
                              depth, fr.get("depth_format", "none") if depth else "none")
            sent += 1
        return finish(client, sent, started)
    finally:
        client.close()


def cmd_bad_frames(a):
    """One stream: a NaN pose, an unknown pixel format, a payload shorter than the size
    needs, then one good frame (queued: the stream went on). 8x6 pixels."""
    w, h = 8, 6
    eye = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    grey = struct.pack("<3f", 0.5, 0.5, 0.5) * (w * h)
    k = (8.0, 8.0, 3.5, 2.5, w, h)
    client = Client(*a.to, timeout=a.timeout).connect()
    try:
        client.hello("lossless", "matfusion_client.py bad-frames")
        started = time.monotonic()
        client.send_frame(0, 0.0, [math.nan] + eye[1:], *k, "rgb_f32", grey)
        client.send_frame(1, 0.1, eye, *k, 9, b"\0" * (w * h * 6), check=False)
        client.send_frame(2, 0.2, eye, *k, "rgb_f16", b"\0" * (w * h * 6 - 6), check=False)
        client.send_frame(3, 0.3, eye, *k, "rgb_f32", grey)
        return finish(client, 4, started)
    finally:
        client.close()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("send-raw", help="stream a raw dump folder (DIR/frames.json and payload files)")
    s.add_argument("dir")
    s.add_argument("--mode", choices=sorted(MODES), default="lossless")
    s.add_argument("--realtime", action="store_true", help="release frames at their timestamps")
    s.add_argument("--name", default="matfusion_client.py send-raw")
    b = sub.add_parser("bad-frames", help="send three bad frames and a good one; print the server's reasons")
    for q in (s, b):
        q.add_argument("--to", type=parse_addr, default=("127.0.0.1", 7878), metavar="HOST:PORT")
        q.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the server")
    a = p.parse_args(argv)
    try:
        return cmd_send_raw(a) if a.cmd == "send-raw" else cmd_bad_frames(a)
    except (OSError, ValueError, WireError) as e:
        print("matfusion_client: %s" % e, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
