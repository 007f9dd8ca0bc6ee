"""Capture on one network interface (AF_PACKET, needs root) until SIGINT/SIGTERM; then write a
JSON summary of what crossed it, per direction: frames, bytes, ethertypes, UDP datagrams, the
RTPS ones (payload starting b"RTPS") and their UDP ports and IPv4 sources/destinations, and
the later fragments of datagrams larger than the MTU (no UDP header of their own).

Used by test_multihost.py inside a network namespace: ``multihost_capture.py IFNAME OUT.json``;
prints ``capturing`` once the socket is bound."""
import json
import signal
import socket
import struct
import sys

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def main(ifname: str, out: str) -> None:
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.setsockopt(socket.SOL_SOCKET, 33, 16 << 20)   # SO_RCVBUFFORCE: no drops in bursts
    sock.bind((ifname, 0))
    sock.settimeout(0.1)
    stop = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.append(1))
    dirs = {d: {"frames": 0, "bytes": 0, "ethertypes": {}, "udp": 0, "rtps": 0, "other_udp": 0,
                "fragments": 0, "not_udp": {},
                "rtps_ports": {}, "ip_pairs": set()} for d in ("out", "in")}
    print("capturing", flush=True)
    while not stop:
        try:
            frame, addr = sock.recvfrom(65535)
        except socket.timeout:
            continue
        except InterruptedError:
            continue
        d = dirs["out" if addr[2] == PACKET_OUTGOING else "in"]
        d["frames"] += 1
        d["bytes"] += len(frame)
        ethertype = struct.unpack_from("!H", frame, 12)[0]
        d["ethertypes"][f"0x{ethertype:04x}"] = d["ethertypes"].get(f"0x{ethertype:04x}", 0) + 1
        if ethertype == 0x0800 and frame[14 + 9] != 17:     # the kernel's: IGMP reports of the
            ihl = (frame[14] & 0x0F) * 4                    # multicast sockets, ICMP errors
            key = {1: f"icmp{frame[14 + ihl]}", 2: "igmp"}.get(frame[14 + 9],
                                                              f"proto{frame[14 + 9]}")
            d["not_udp"][key] = d["not_udp"].get(key, 0) + 1
        if ethertype != 0x0800 or frame[14 + 9] != 17:      # IPv4 UDP only
            continue
        ihl = (frame[14] & 0x0F) * 4
        if struct.unpack_from("!H", frame, 14 + 6)[0] & 0x1FFF:   # a later fragment: no header
            d["fragments"] += 1
            continue
        src, dst = socket.inet_ntoa(frame[26:30]), socket.inet_ntoa(frame[30:34])
        dport = struct.unpack_from("!H", frame, 14 + ihl + 2)[0]
        payload = frame[14 + ihl + 8:]
        d["udp"] += 1
        if payload[:4] == b"RTPS":
            d["rtps"] += 1
            d["rtps_ports"][dport] = d["rtps_ports"].get(dport, 0) + 1
            d["ip_pairs"].add(f"{src}>{dst}")
        else:
            d["other_udp"] += 1
    packets, drops = struct.unpack("II", sock.getsockopt(263, 6, 8))   # PACKET_STATISTICS
    dirs["dropped"] = drops
    for d in (dirs["out"], dirs["in"]):
        d["rtps_ports"] = {str(k): v for k, v in sorted(d["rtps_ports"].items())}
        d["ip_pairs"] = sorted(d["ip_pairs"])
    with open(out, "w") as f:
        json.dump(dirs, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
