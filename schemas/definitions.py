"""The bundled .msg definitions and the schema text in ROS 2 bag form."""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

_SEPARATOR = "=" * 80
_BUILTIN = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


def _short(type_name: str) -> str:
    """``sensor_msgs/msg/Imu`` -> ``sensor_msgs/Imu``."""
    return type_name.replace("/msg/", "/")


@cache
def msg_text(type_name: str) -> str:
    """The bundled .msg text of ``type_name`` (``pkg/Name`` or ``pkg/msg/Name``)."""
    package, name = _short(type_name).split("/")
    path = resources.files("imulog.schemas") / "msg" / f"{package}__{name}.msg"
    return path.read_text()


def _dependencies(type_name: str, package: str) -> list[str]:
    """Message types used by the fields of ``type_name``, as ``pkg/Name``, in order of use."""
    found = []
    for line in msg_text(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = re.sub(r"\[.*\]$", "", line.split()[0])
        if field_type in _BUILTIN or "=" in line.split()[1]:
            continue
        if "/" not in field_type:
            field_type = f"{package}/{field_type}"
        found.append(_short(field_type))
    return found


@cache
def schema_text(type_name: str) -> str:
    """Schema text in ROS 2 bag form: the type's definition, then each dependency (depth first,
    each once) after a line of 80 ``=`` and ``MSG: pkg/Name``."""
    root = _short(type_name)
    order: list[str] = []

    def visit(name: str) -> None:
        for dep in _dependencies(name, name.split("/")[0]):
            if dep not in order and dep != root:
                order.append(dep)
                visit(dep)

    visit(root)
    parts = [msg_text(root).rstrip("\n")]
    for dep in order:
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"
