"""The object dictionary of the robot controller: one CANopen node, CiA 402 multi-axis.

Six axes, objects offset by 0x800 per axis (axis k, 0-based, adds ``k * 0x800``):

=======  ==========  ==================================  ======
index    type        name                                access
=======  ==========  ==================================  ======
0x6040   UNSIGNED16  controlword                         rw
0x6041   UNSIGNED16  statusword                          ro
0x6060   INTEGER8    modes of operation (1 = profile     rw
                     position)
0x6061   INTEGER8    modes of operation display          ro
0x6064   INTEGER32   position actual value (counts)      ro
0x606C   INTEGER32   velocity actual value (counts/s)    ro
0x607A   INTEGER32   target position (counts)            rw
0x6081   UNSIGNED32  profile velocity (counts/s)         rw
0x6083   UNSIGNED32  profile acceleration (counts/s^2)   rw
0x6084   UNSIGNED32  profile deceleration (counts/s^2)   rw
=======  ==========  ==================================  ======

PDOs: TPDO1-3 carry the position actual values of axes 1-2, 3-4, 5-6 (COB-IDs
0x180/0x280/0x380 + node id); RPDO1-3 carry the target positions the same way (COB-IDs
0x200/0x300/0x400 + node id). Controlwords, modes, profile velocities, accelerations
and decelerations go by SDO (the link writes all three profile objects before every
move, so the controller never moves with a value left over from another master).
The heartbeat period is 0x1017. :func:`build_eds` writes the shipped
``configs/canopen/robot_controller.eds``.
"""

from __future__ import annotations

N_AXES = 6
AXIS_OFFSET = 0x800
CONTROLWORD, STATUSWORD, MODE, MODE_DISPLAY = 0x6040, 0x6041, 0x6060, 0x6061
POSITION_ACTUAL, VELOCITY_ACTUAL, TARGET_POSITION, PROFILE_VELOCITY = (0x6064, 0x606C, 0x607A,
                                                                       0x6081)
PROFILE_ACCELERATION, PROFILE_DECELERATION = 0x6083, 0x6084
PROFILE_POSITION = 1

_TYPES = {"UNSIGNED8": 0x0005, "UNSIGNED16": 0x0006, "UNSIGNED32": 0x0007,
          "INTEGER8": 0x0002, "INTEGER32": 0x0004}
_AXIS_OBJECTS = [
    (CONTROLWORD, "Controlword", "UNSIGNED16", "rw", 0),
    (STATUSWORD, "Statusword", "UNSIGNED16", "ro", 0),
    (MODE, "Modes of operation", "INTEGER8", "rw", 0),
    (MODE_DISPLAY, "Modes of operation display", "INTEGER8", "ro", 0),
    (POSITION_ACTUAL, "Position actual value", "INTEGER32", "ro", 0),
    (VELOCITY_ACTUAL, "Velocity actual value", "INTEGER32", "ro", 0),
    (TARGET_POSITION, "Target position", "INTEGER32", "rw", 0),
    (PROFILE_VELOCITY, "Profile velocity", "UNSIGNED32", "rw", 0),
    (PROFILE_ACCELERATION, "Profile acceleration", "UNSIGNED32", "rw", 0),
    (PROFILE_DECELERATION, "Profile deceleration", "UNSIGNED32", "rw", 0),
]


def index(obj: int, axis: int) -> int:
    """Object index of ``obj`` (the axis-1 index) for axis 0..5."""
    return obj + AXIS_OFFSET * axis


def _var(lines: list[str], idx: int, name: str, typ: str, access: str, default: int,
         sub: int | None = None, pdo: bool = False) -> None:
    head = f"[{idx:04X}]" if sub is None else f"[{idx:04X}sub{sub}]"
    lines += [head, f"ParameterName={name}", "ObjectType=0x7",
              f"DataType=0x{_TYPES[typ]:04X}", f"AccessType={access}",
              f"DefaultValue={default}", f"PDOMapping={1 if pdo else 0}", ""]


def _record(lines: list[str], idx: int, name: str, subs: list[tuple[str, str, str, int]]) -> None:
    lines += [f"[{idx:04X}]", f"ParameterName={name}", "ObjectType=0x9",
              f"SubNumber={len(subs) + 1}", ""]
    _var(lines, idx, "Highest sub-index supported", "UNSIGNED8", "ro", len(subs), sub=0)
    for k, (n, t, a, d) in enumerate(subs, start=1):
        _var(lines, idx, n, t, a, d, sub=k)


def build_eds(heartbeat_ms: int = 100) -> str:
    """The EDS text of the controller (node id $NODEID where COB-IDs depend on it)."""
    mandatory = ["0x1000", "0x1001", "0x1018"]
    optional = ["0x1017"] + [f"0x{0x1400 + k:04X}" for k in range(3)] \
        + [f"0x{0x1600 + k:04X}" for k in range(3)] + [f"0x{0x1800 + k:04X}" for k in range(3)] \
        + [f"0x{0x1A00 + k:04X}" for k in range(3)]
    manufacturer = [f"0x{index(o[0], a):04X}" for a in range(N_AXES) for o in _AXIS_OBJECTS]
    lines = ["[FileInfo]", "FileName=robot_controller.eds", "FileVersion=1",
             "Description=dialcal 6-axis CiA 402 robot controller (emulated and real)", "",
             "[DeviceInfo]", "VendorName=dialcal", "ProductName=6-axis robot controller",
             "BaudRate_1000=1", "SimpleBootUpSlave=1", "NrOfRXPDO=3", "NrOfTXPDO=3",
             "LSS_Supported=0", "", "[DummyUsage]",
             *[f"Dummy000{k}=0" for k in range(1, 8)], "", "[Comments]", "Lines=0", ""]
    for name, objs in (("MandatoryObjects", mandatory), ("OptionalObjects", optional),
                       ("ManufacturerObjects", manufacturer)):
        lines += [f"[{name}]", f"SupportedObjects={len(objs)}"]
        lines += [f"{k + 1}={o}" for k, o in enumerate(objs)]
        lines.append("")
    _var(lines, 0x1000, "Device type", "UNSIGNED32", "ro", 0x00060192)
    _var(lines, 0x1001, "Error register", "UNSIGNED8", "ro", 0)
    _var(lines, 0x1017, "Producer heartbeat time", "UNSIGNED16", "rw", heartbeat_ms)
    _record(lines, 0x1018, "Identity object", [("Vendor-ID", "UNSIGNED32", "ro", 0xD1A1),
                                               ("Product code", "UNSIGNED32", "ro", 680),
                                               ("Revision number", "UNSIGNED32", "ro", 1),
                                               ("Serial number", "UNSIGNED32", "ro", 1)])
    for k in range(3):
        for base, cob, what in ((0x1400, 0x200 + 0x100 * k, "RPDO"),
                                (0x1800, 0x180 + 0x100 * k, "TPDO")):
            subs = [("COB-ID", "UNSIGNED32", "rw", 0), ("Transmission type", "UNSIGNED8",
                                                        "rw", 255)]
            _record(lines, base + k, f"{what}{k + 1} communication parameter", subs)
            # COB-ID with the node id (canopen resolves $NODEID expressions)
            text = "\n".join(lines)
            marker = f"[{base + k:04X}sub1]\nParameterName=COB-ID"
            text = text.replace(marker + "\nObjectType=0x7\nDataType=0x0007\nAccessType=rw\n"
                                "DefaultValue=0", marker + "\nObjectType=0x7\nDataType=0x0007\n"
                                f"AccessType=rw\nDefaultValue=$NODEID+0x{cob:X}")
            lines = text.split("\n")
        for base, obj, what in ((0x1600, TARGET_POSITION, "RPDO"),
                                (0x1A00, POSITION_ACTUAL, "TPDO")):
            subs = [(f"Mapped object {m + 1}", "UNSIGNED32", "rw",
                     (index(obj, 2 * k + m) << 16) | 0x20) for m in range(2)]
            _record(lines, base + k, f"{what}{k + 1} mapping parameter", subs)
    for a in range(N_AXES):
        for obj, name, typ, access, default in _AXIS_OBJECTS:
            pdo = obj in (POSITION_ACTUAL, TARGET_POSITION)
            _var(lines, index(obj, a), f"Axis {a + 1} {name}", typ, access, default, pdo=pdo)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # regenerate the shipped file
    from pathlib import Path

    out = Path(__file__).resolve().parents[1] / "configs" / "canopen" / "robot_controller.eds"
    out.write_text(build_eds())
    print(f"wrote {out}")
