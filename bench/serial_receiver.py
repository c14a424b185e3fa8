#!/usr/bin/env python3
"""Plays a u-blox F9 on the serial firmware's USART1 for bench/serial_realtime.sh.

Usage: serial_receiver.py ROVER_SOCKET OUT_SOCKET ROVER_UBX. Connects to QEMU's two Unix
sockets (USART1, then USART3), waits for the ready sentence on USART3, acknowledges every
UBX-CFG command that comes on USART1 (ACK-ACK) until the configuration's sentence comes, then
writes the whole of ROVER_UBX into USART1 and reads USART3 until it has been quiet for 20 s.
Prints the number of rover epochs (RXM-RAWX frames) sent.
"""
import socket
import sys
import threading
import time


def connect(path):
    for _ in range(2000):
        try:
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(path)
            return s
        except OSError:
            time.sleep(0.02)
    sys.exit(f"cannot connect to {path}")


def frames(data):
    """(class, id, whole frame) of the well-formed UBX frames in data, and the rest."""
    out, i = [], 0
    while True:
        i = data.find(b"\xb5\x62", i)
        if i < 0 or len(data) - i < 8:
            return out, data[max(i, 0):] if i >= 0 else b""
        n = 8 + int.from_bytes(data[i + 4:i + 6], "little")
        if len(data) - i < n:
            return out, data[i:]
        out.append((data[i + 2], data[i + 3], data[i:i + n]))
        i += n


def ubx(cls, mid, payload):
    body = bytes([cls, mid]) + len(payload).to_bytes(2, "little") + payload
    a = b = 0
    for x in body:
        a = (a + x) & 0xFF
        b = (b + a) & 0xFF
    return b"\xb5\x62" + body + bytes([a, b])


def line(sock):
    got = b""
    while not got.endswith(b"\r\n"):
        c = sock.recv(1)
        if not c:
            sys.exit("USART3 closed")
        got += c
    return got


rover, out = connect(sys.argv[1]), connect(sys.argv[2])
stream = open(sys.argv[3], "rb").read()
line(out)  # the ready sentence
rover.settimeout(0.01)
out.settimeout(0.01)
pending, status = b"", b""
while not status.endswith(b"\r\n"):
    try:
        pending += rover.recv(4096)
    except socket.timeout:
        pass
    found, pending = frames(pending)
    for cls, mid, _ in found:
        if cls == 0x06:
            rover.sendall(ubx(0x05, 0x01, bytes([cls, mid])))
    try:
        status += out.recv(1)
    except socket.timeout:
        pass
print(status.decode().strip(), file=sys.stderr)
out.settimeout(20)
received = [0]


def drain():
    try:
        while True:
            chunk = out.recv(65536)
            if not chunk:
                return
            received[0] += len(chunk)
    except socket.timeout:
        return


reader = threading.Thread(target=drain)
reader.start()
rover.settimeout(None)
rover.sendall(stream)
reader.join()
epochs = sum(1 for cls, mid, _ in frames(stream)[0] if (cls, mid) == (0x02, 0x15))
print(f"{received[0]} output bytes", file=sys.stderr)
print(epochs)
