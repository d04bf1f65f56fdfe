"""Refresh the plotly.js bundle the HTML report inlines (src/counterfault/report/vendor/).

    python3 tools/vendor_plotly.py [VERSION]        # or: make vendor-plotly [PLOTLY_JS=VERSION]

Fetches npm's ``plotly.js-basic-dist-min`` (MIT; the official partial bundle of plotly.js
with the scatter, bar and pie traces, all the report draws) through the ordinary client,
``npm pack``, checks the tarball against the integrity hash the registry states for it,
and writes ``plotly-basic.min.js``, its licence (``LICENSE.plotly.js``) and
``plotly-js.json`` (package, version, upstream repository, the tarball's integrity and the
script's sha256, which ``tests/test_report_html.py`` checks).  Without VERSION it takes the
version recorded in plotly-js.json.  Needs npm; building or opening a report never does.
"""

from __future__ import annotations

import base64
import hashlib
import json
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

PACKAGE = "plotly.js-basic-dist-min"
SCRIPT = "plotly-basic.min.js"
VENDOR = Path(__file__).resolve().parent.parent / "src" / "counterfault" / "report" / "vendor"


def main() -> None:
    record = VENDOR / "plotly-js.json"
    if len(sys.argv) > 1:
        version = sys.argv[1]
    else:
        version = json.loads(record.read_text())["version"]
    with tempfile.TemporaryDirectory() as tmp:
        got = subprocess.run(
            ["npm", "pack", "--json", f"{PACKAGE}@{version}"],
            cwd=tmp,
            capture_output=True,
            text=True,
            check=True,
        )
        meta = json.loads(got.stdout)[0]
        tgz = Path(tmp) / meta["filename"]
        algo, _, want = meta["integrity"].partition("-")
        have = base64.b64encode(hashlib.new(algo, tgz.read_bytes()).digest()).decode()
        if have != want:
            raise SystemExit(f"{tgz.name}: integrity {algo} {have} != the registry's {want}")
        with tarfile.open(tgz) as tar:
            js = tar.extractfile(f"package/{SCRIPT}").read()  # type: ignore[union-attr]
            licence = tar.extractfile("package/LICENSE").read()  # type: ignore[union-attr]
    if b"</script" in js.lower():
        raise SystemExit(f"{SCRIPT} holds '</script' and cannot be inlined")
    if f"v{version}".encode() not in js[:400]:
        raise SystemExit(f"{SCRIPT}: its header does not name v{version}")
    VENDOR.mkdir(parents=True, exist_ok=True)
    (VENDOR / SCRIPT).write_bytes(js)
    (VENDOR / "LICENSE.plotly.js").write_bytes(licence)
    info = {
        "package": PACKAGE,
        "version": meta["version"],
        "license": "MIT",
        "upstream": "https://github.com/plotly/plotly.js",
        "fetched_with": f"npm pack {PACKAGE}@{meta['version']}",
        "tarball_integrity": meta["integrity"],
        "file": SCRIPT,
        "sha256": hashlib.sha256(js).hexdigest(),
        "bytes": len(js),
    }
    record.write_text(json.dumps(info, indent=2) + "\n")
    print(f"wrote {VENDOR / SCRIPT} ({len(js)} bytes, sha256 {info['sha256']})")


if __name__ == "__main__":
    main()
