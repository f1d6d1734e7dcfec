"""``tube-modal security init KEYSTORE``: SROS2 for the suite, on top of ``ros2 security``.

Makes (or adds to) a keystore with one enclave per node, ``/tube_modal_ros/<node>``, and
an operator enclave, ``/tube_modal_ros/operator``, each with a permissions document signed
from the policy the package ships (``security/policy.xml``) for the given namespace and
domain. The nodes then run under rclpy with ``--ros-args --enclave /tube_modal_ros/<node>``
(the launch file passes them) and ``ROS_SECURITY_KEYSTORE``, ``ROS_SECURITY_ENABLE=true``,
``ROS_SECURITY_STRATEGY=Enforce``; the operator's tools with
``ROS_SECURITY_ENCLAVE_OVERRIDE=/tube_modal_ros/operator``. docs/security.md says what that
protects and what it does not.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import ConfigError
from .verb import VerbExtension

ENCLAVE_ROOT = "/tube_modal_ros"
POLICY_NAMESPACE = 'ns="/tube"'
_ENCLAVE = re.compile(r'<enclave path="([^"]+)">')


class SecurityVerb(VerbExtension):
    """SROS2 keystore, enclaves and permissions for the suite"""

    name = "security"
    help = "SROS2 for the suite: a keystore, an enclave per node and the operator's (init)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
        init = actions.add_parser(
            "init", help="make the keystore, the enclaves and their signed permissions"
        )
        init.add_argument("keystore", help="keystore folder (made if missing)")
        init.add_argument("--namespace", default="tube", help="the suite's namespace (tube)")
        init.add_argument(
            "--domain-id", type=int, help="DDS domain the permissions grant (ROS_DOMAIN_ID or 0)"
        )
        init.add_argument("--policy", help="policy file (default: the package's)")

    def main(self, *, args: argparse.Namespace) -> int:
        return init_keystore(
            Path(args.keystore), args.namespace, args.domain_id, args.policy and Path(args.policy)
        )


def policy_path() -> Path:
    """The policy the package ships."""
    from ..config import share_dir

    return share_dir() / "security" / "policy.xml"


def policy_for(namespace: str, source: Path | None = None) -> str:
    """The policy's text with the suite's namespace in every profile."""
    from ..runtime.dds.context import normalize_namespace

    text = (source or policy_path()).read_text()
    if POLICY_NAMESPACE not in text:
        message = f"policy {source or policy_path()} has no profile of {POLICY_NAMESPACE}"
        raise ConfigError(message)
    return text.replace(POLICY_NAMESPACE, f'ns="{normalize_namespace(namespace)}"')


def enclaves(policy: str) -> list[str]:
    """The enclaves a policy names, in its order."""
    return _ENCLAVE.findall(policy)


def init_keystore(
    keystore: Path, namespace: str, domain_id: int | None, source: Path | None = None
) -> int:
    """Make the keystore, every enclave of the policy and their signed permissions."""
    ros2 = shutil.which("ros2")
    if ros2 is None:
        message = (
            "tube-modal security init signs with ROS 2's `ros2 security` (sros2), and no "
            "`ros2` is on PATH: source a ROS 2 that has it (on Debian also python3-lxml)"
        )
        raise ConfigError(message)
    if domain_id is None:
        text = os.environ.get("ROS_DOMAIN_ID", "0").strip() or "0"
        if not text.isdigit():
            message = f"ROS_DOMAIN_ID={text!r} is not a domain id; give --domain-id"
            raise ConfigError(message)
        domain_id = int(text)
    if not 0 <= domain_id <= 232:
        message = f"domain id {domain_id} is outside the allowed range [0, 232]"
        raise ConfigError(message)
    policy = policy_for(namespace, source)
    keystore = keystore.resolve()
    with tempfile.TemporaryDirectory() as folder:
        rendered = Path(folder) / "policy.xml"
        rendered.write_text(policy)
        done = subprocess.run(
            [ros2, "security", "generate_artifacts", "-k", str(keystore), "-p", str(rendered)],
            env={**os.environ, "ROS_DOMAIN_ID": str(domain_id)},
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
    made = [e for e in enclaves(policy) if _signed(keystore, e)]
    if done.returncode != 0 or len(made) != len(enclaves(policy)):
        said = (done.stderr or done.stdout).strip().splitlines()
        missing = sorted(set(enclaves(policy)) - set(made))
        message = (
            f"ros2 security generate_artifacts failed (exit {done.returncode}; enclaves not "
            f"made: {', '.join(missing) or 'none'}): {said[-1] if said else 'no output'}"
        )
        raise ConfigError(message)
    (keystore / "tube_modal_ros_policy.xml").write_text(policy)
    print(
        f"keystore {keystore}: {len(made)} enclaves ({', '.join(made)}) for namespace "
        f"{namespace}, domain {domain_id}"
    )
    print(
        f"export ROS_SECURITY_KEYSTORE={keystore} ROS_SECURITY_ENABLE=true "
        "ROS_SECURITY_STRATEGY=Enforce"
    )
    return 0


def _signed(keystore: Path, enclave: str) -> bool:
    folder = keystore / "enclaves" / enclave.lstrip("/")
    return all((folder / name).is_file() for name in ("cert.pem", "key.pem", "permissions.p7s"))
