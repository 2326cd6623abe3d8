"""A joint node of the CCP protocol built from other people's code only: python-can's `slcan`
interface on a serial port (one end of a pseudo-terminal pair in the tests), cantools reading
schemas/ccp_node.dbc, and autosar-e2e for the E2E profile 1 header. It proves that the wire
format is what the DBC says, independently of ccp's codec.

    slcan_peer.py DEVICE DBC [--idle S] [--max-s S] [--period S]

Prints `ready` on stdout once the port is open. Then it answers every COMMAND_0 it decodes with
a STATE_0 (its own alive counter, 0 to 14, CRC by autosar-e2e): the joint and the pilot follow
a sine of --period seconds, and a GAIT_EVENT_L heel strike is sent at the start of every period;
a HEARTBEAT_NODE0 (operational) goes out every 100 ms, as the controller waits for it before
commanding torque.
It checks each command: the E2E CRC (autosar-e2e), the alive counter sequence, the signals the
DBC defines; the longest time between two commands is reported (a stalled peer). It ends when no command has come for --idle seconds after the first one, or after
--max-s seconds, and prints a JSON report on stdout.
"""

import argparse
import json
import math
import sys
import time

import can
import cantools
from e2e import p01

COUNTER_MODULO = 15  # AUTOSAR E2E profile 1: 0..14, 15 is reserved


def state_frame(db, counter, t, period):
    """STATE_0 at time t: a knee flexing 0.2..1.0 rad, the pilot 0.02 rad ahead."""
    w = 2 * math.pi / period
    msg = db.get_message_by_name("STATE_0")
    signals = {
        "Crc": 0,
        "Counter": counter,
        "Fault": 0,
        "Limit": 0,
        "EStopLatched": 0,
        "Calibrated": 1,
        "Angle": 0.6 - 0.4 * math.cos(w * t),
        "Velocity": 0.4 * w * math.sin(w * t),
        "PilotAngle": 0.62 - 0.4 * math.cos(w * t),
    }
    data = bytearray(msg.encode(signals, scaling=True))
    p01.e2e_p01_protect(data, msg.frame_id, increment_counter=False)
    return msg.frame_id, data


def heel_strike_frame(db, counter, count):
    msg = db.get_message_by_name("GAIT_EVENT_L")
    data = bytearray(msg.encode({"Crc": 0, "Counter": counter, "Kind": 0, "EventCount": count}))
    p01.e2e_p01_protect(data, msg.frame_id, increment_counter=False)
    return msg.frame_id, data


def heartbeat_frame(db, counter, uptime_ms):
    msg = db.get_message_by_name("HEARTBEAT_NODE0")
    data = bytearray(msg.encode({"Crc": 0, "Counter": counter, "State": 1, "Uptime": uptime_ms},
                                scaling=True))
    p01.e2e_p01_protect(data, msg.frame_id, increment_counter=False)
    return msg.frame_id, data


class Peer:
    def __init__(self, bus, db, period):
        self.bus, self.db, self.period = bus, db, period
        self.command = db.get_message_by_name("COMMAND_0")
        self.report = {
            "commands": 0,
            "e2e_failures": 0,
            "counter_errors": 0,
            "modes": {},
            "torques": [],
            "signals": sorted(s.name for s in self.command.signals),
            "states_sent": 0,
            "heel_strikes_sent": 0,
            "other_frames": 0,
            "longest_gap_s": 0.0,
            # Every frame sent, in order, as [id, payload hex]: the controller must have
            # received a prefix of this list (everything but what came after its last tick).
            "sent_frames": [],
        }
        self.last_counter = None
        self.state_counter = 0
        self.shoe_counter = 0
        self.hb_counter = 0
        self.last_hb = None
        self.t0 = None
        self.cycle = -1

    def send(self, frame_id, data):
        self.bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
        self.report["sent_frames"].append([frame_id, bytes(data).hex()])

    def on_command(self, msg):
        r = self.report
        data = bytearray(msg.data)
        if not p01.e2e_p01_check(data, msg.arbitration_id):
            r["e2e_failures"] += 1
            return
        decoded = self.command.decode(bytes(data), decode_choices=False, scaling=True)
        counter = decoded["Counter"]
        if self.last_counter is not None and counter != (self.last_counter + 1) % COUNTER_MODULO:
            r["counter_errors"] += 1
        self.last_counter = counter
        r["commands"] += 1
        mode = str(decoded["Mode"])
        r["modes"][mode] = r["modes"].get(mode, 0) + 1
        r["torques"].append(decoded["Torque"])
        self.answer()

    def answer(self):
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now
        t = now - self.t0
        if self.last_hb is None or now - self.last_hb >= 0.1:
            self.last_hb = now
            self.send(*heartbeat_frame(self.db, self.hb_counter, int(1000 * t)))
            self.hb_counter = (self.hb_counter + 1) % COUNTER_MODULO
            self.report["heartbeats_sent"] = self.report.get("heartbeats_sent", 0) + 1
        cycle = int(t // self.period)
        if cycle > self.cycle:
            self.cycle = cycle
            self.send(*heel_strike_frame(self.db, self.shoe_counter, cycle + 1))
            self.shoe_counter = (self.shoe_counter + 1) % COUNTER_MODULO
            self.report["heel_strikes_sent"] += 1
        self.send(*state_frame(self.db, self.state_counter, t, self.period))
        self.state_counter = (self.state_counter + 1) % COUNTER_MODULO
        self.report["states_sent"] += 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("device")
    ap.add_argument("dbc")
    ap.add_argument("--idle", type=float, default=1.0)
    ap.add_argument("--max-s", type=float, default=60.0)
    ap.add_argument("--period", type=float, default=1.1)
    args = ap.parse_args()
    db = cantools.database.load_file(args.dbc)
    bus = can.Bus(interface="slcan", channel=args.device, bitrate=1000000, sleep_after_open=0)
    peer = Peer(bus, db, args.period)
    print("ready", flush=True)
    start = time.monotonic()
    last = None
    try:
        while time.monotonic() - start < args.max_s:
            msg = bus.recv(timeout=0.05)
            now = time.monotonic()
            if msg is None:
                if last is not None and now - last > args.idle:
                    break
                continue
            if msg.arbitration_id == peer.command.frame_id and not msg.is_extended_id:
                if last is not None:
                    gap = peer.report["longest_gap_s"]
                    peer.report["longest_gap_s"] = max(gap, now - last)
                last = now
                peer.on_command(msg)
            else:
                peer.report["other_frames"] += 1
    finally:
        bus.shutdown()
    print(json.dumps(peer.report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
