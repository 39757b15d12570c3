"""Print the Debian mirror this machine's apt uses for SUITE (argv[1]); exit 1 if none.

Reads the deb822 ``/etc/apt/sources.list.d/*.sources`` files and the one-line
``/etc/apt/sources.list`` format, so that no host name is written into the project.
"""

from __future__ import annotations

import sys
from pathlib import Path


def mirrors(suite: str, root: Path = Path("/etc/apt")) -> list[str]:
    """URIs of enabled ``deb`` entries that carry ``suite`` and the main component."""
    found: list[str] = []
    for f in sorted((root / "sources.list.d").glob("*.sources")):
        for stanza in f.read_text().split("\n\n"):
            fields: dict[str, str] = {}
            for line in stanza.splitlines():
                if line.strip().startswith("#") or ":" not in line:
                    continue
                k, v = line.split(":", 1)
                fields[k.strip().lower()] = v.strip()
            if fields.get("enabled", "yes").lower() == "no":
                continue
            if (
                "deb" in fields.get("types", "").split()
                and suite in fields.get("suites", "").split()
            ):
                found += fields.get("uris", "").split()
    lst = root / "sources.list"
    if lst.exists():
        for line in lst.read_text().splitlines():
            parts = line.split("#", 1)[0].split()
            while len(parts) > 1 and parts[1].startswith("["):  # deb [options] uri suite ...
                parts.pop(1)
            if len(parts) >= 3 and parts[0] == "deb" and parts[2] == suite:
                found.append(parts[1])
    return [u for u in found if "debian" in u and "security" not in u]


if __name__ == "__main__":
    got = mirrors(sys.argv[1] if len(sys.argv) > 1 else "bookworm")
    if not got:
        print("apt_mirror: no Debian mirror for that suite in /etc/apt", file=sys.stderr)
        sys.exit(1)
    print(got[0])
