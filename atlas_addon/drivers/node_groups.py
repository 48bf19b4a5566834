"""The add-on's Geometry Nodes groups (:mod:`.stage`'s identity, :mod:`.correctives.sink`'s offsets):
one shared group per file, rebuilt when the add-on's version of it changes. Both take the body's
geometry and one object and return geometry."""

from __future__ import annotations

from collections.abc import Callable

import bpy


def object_input_group(
    name: str, version: int, socket: str, description: str, build: Callable[..., list]
) -> bpy.types.NodeTree:
    """The group ``name`` (Geometry + Object ``socket`` in, Geometry out), built by
    ``build(nodes, link, group_input, group_output, object_info) -> [nodes between, in order]`` when
    missing or of another ``version``."""
    ng = bpy.data.node_groups.get(name)
    if ng is not None and ng.get("atlas_version") == version:
        return ng
    if ng is None:
        ng = bpy.data.node_groups.new(name, "GeometryNodeTree")
    ng.nodes.clear()
    ng.interface.clear()
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    sock = ng.interface.new_socket(socket, in_out="INPUT", socket_type="NodeSocketObject")
    sock.description = description
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n, link = ng.nodes, ng.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    info = n.new("GeometryNodeObjectInfo")
    link(gin.outputs[socket], info.inputs["Object"])
    middle = build(n, link, gin, gout, info)
    for i, node in enumerate((gin, info, *middle, gout)):
        node.location = (200 * i, 0)
    ng["atlas_version"] = version
    return ng


def input_identifier(ng, socket: str) -> str:
    """The modifier key of the group's input ``socket``."""
    for item in ng.interface.items_tree:
        if getattr(item, "in_out", None) == "INPUT" and item.name == socket:
            return item.identifier
    raise RuntimeError(f"node group has no {socket} input")
