"""Generate the Python code of the wire contract (`make proto`).

    python scripts/gen_proto.py [--out DIR]

Writes `vlc/v1/critic_pb2.py` and `.pyi` under DIR (default: the vlc_client.proto package,
where the generated code is committed). The test of the committed code calls this with a
temporary DIR and compares the bytes.
"""

import argparse
import pathlib
import sys

from grpc_tools import protoc

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROTO_ROOT = ROOT / "proto"
DEFAULT_OUT = ROOT / "client" / "src" / "vlc_client" / "proto"
PROTOS = ["vlc/v1/critic.proto"]


def generate(out: pathlib.Path) -> list[pathlib.Path]:
    out.mkdir(parents=True, exist_ok=True)
    args = ["protoc", f"-I{PROTO_ROOT}", f"--python_out={out}", f"--pyi_out={out}", *PROTOS]
    if protoc.main(args) != 0:
        raise SystemExit(f"protoc failed on {PROTOS}")
    # Make the generated tree importable as vlc_client.proto.vlc.v1.
    for pkg in (out / "vlc", out / "vlc" / "v1"):
        (pkg / "__init__.py").touch()
    return sorted(p for p in out.rglob("*") if p.suffix in {".py", ".pyi"})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    for path in generate(args.out):
        print(path.relative_to(args.out) if path.is_relative_to(args.out) else path)


if __name__ == "__main__":
    sys.exit(main())
