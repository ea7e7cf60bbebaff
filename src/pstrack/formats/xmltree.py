"""A small XML reader that keeps each element's line: errors in CVAT files name the line.

``xml.etree`` forgets where an element was; this builds the same ``Element`` tree with
Python's expat parser and records the 1-based source line of every element. A truncated
or malformed file is a :class:`~pstrack.errors.PstrackError` naming the file and line.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from xml.parsers import expat

from pstrack.errors import PstrackError


class LinedTree:
    """An XML document: ``root`` (an ``ElementTree.Element``) and ``line(element)``."""

    def __init__(self, root: ET.Element, lines: dict[int, int], path: Path | None):
        self.root = root
        self._lines = lines
        self.path = path

    def line(self, element: ET.Element) -> int | None:
        """1-based line where ``element`` starts."""
        return self._lines.get(id(element))

    def error(self, message: str, element: ET.Element | None = None) -> PstrackError:
        """A :class:`PstrackError` at ``element`` (file and line)."""
        return PstrackError(message, self.path, None if element is None else self.line(element))


def parse_xml(data: bytes, path: Path | None = None) -> LinedTree:
    """Parse XML bytes into a :class:`LinedTree`; ``path`` names the file in errors."""
    parser = expat.ParserCreate()
    stack: list[ET.Element] = []
    lines: dict[int, int] = {}
    texts: list[list[str]] = []
    root: list[ET.Element] = []

    def start(tag, attrs):
        el = ET.Element(tag, attrs) if not stack else ET.SubElement(stack[-1], tag, attrs)
        lines[id(el)] = parser.CurrentLineNumber
        if not stack:
            root.append(el)
        stack.append(el)
        texts.append([])

    def end(tag):
        el = stack.pop()
        el.text = "".join(texts.pop()) or None

    def chars(data):
        if texts:
            texts[-1].append(data)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        last_line = data.rstrip().count(b"\n") + 1
        what = "truncated XML file" if exc.lineno >= last_line else "malformed XML"
        raise PstrackError(f"{what}: {expat.errors.messages[exc.code]} (column {exc.offset})",
                           path, exc.lineno) from None
    if not root:
        raise PstrackError("empty XML file", path)
    return LinedTree(root[0], lines, path)
