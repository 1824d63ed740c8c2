"""Hosts for multi-node tests on one machine: Linux network namespaces joined by a bridge.

    with NetnsHosts(["nodea", "nodeb"]) as hosts:
        hosts.run("nodea", ["hostname"])          # runs in nodea's namespace: prints nodea
        hosts.env                                 # CHIMERA_NETNS_MAP for tests/multinode/enter_host.sh

Each host is a network namespace with its loopback and one veth (eth0) on 10.X.Y.0/24, plugged into
a bridge that lives in a namespace of its own (the "switch"), so the hosts reach each other and
nothing else: the machine's own interfaces and addresses are never used. Every host resolves every
host name (/etc/netns/NS/hosts), and tests/multinode/enter_host.sh gives each command its host name.
Files are shared, as on a cluster with a shared file system.

Everything (processes in the namespaces, namespaces, their veths, /etc/netns/NS) is removed on
exit, also after a failure or a half-done setup. Names carry this process's pid, so two test runs
side by side do not meet, and a run that was killed before it could clean up (ctest's timeout) is
swept away by the next one: namespaces "chm<pid>-..." whose pid is gone.
"""
import os
import re
import shlex
import signal
import subprocess
import time
from pathlib import Path

SOURCE_DIR = Path(os.environ.get("CHIMERA_SOURCE_DIR", Path(__file__).resolve().parents[2]))
ENTER_HOST = SOURCE_DIR / "tests" / "multinode" / "enter_host.sh"
ETC_NETNS = Path("/etc/netns")


def _ip(*args, check=True):
    p = subprocess.run(["ip", *map(str, args)], capture_output=True, text=True, timeout=30)
    if check and p.returncode != 0:
        raise RuntimeError(f"ip {' '.join(map(str, args))}: {p.stderr.strip()}")
    return p


def netns_unavailable():
    """'' when this process can create network namespaces, else why not."""
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns add)"
    for tool in ("ip", "nsenter", "unshare"):
        if subprocess.run(["sh", "-c", f"command -v {tool}"], capture_output=True).returncode != 0:
            return f"needs {tool} (iproute2 / util-linux)"
    probe = f"chm{os.getpid()}probe"
    p = _ip("netns", "add", probe, check=False)
    if p.returncode != 0:
        return f"ip netns add does not work here: {p.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return ""


def _remove_netns(ns):
    p = _ip("netns", "pids", ns, check=False)
    for pid in p.stdout.split() if p.returncode == 0 else []:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
    _ip("netns", "del", ns, check=False)
    hosts_dir = ETC_NETNS / ns
    if hosts_dir.is_dir():
        for f in hosts_dir.iterdir():
            f.unlink()
        hosts_dir.rmdir()


def sweep_stale():
    """Removes the namespaces of earlier runs whose process is gone (killed before its cleanup)."""
    p = _ip("netns", "list", check=False)
    for line in p.stdout.splitlines():
        m = re.match(r"(chm(\d+)[a-z]*-\S+)", line)
        if m and not Path(f"/proc/{m.group(2)}").exists():
            _remove_netns(m.group(1))


class NetnsHosts:
    def __init__(self, names, workdir, suffix=""):
        """`suffix` (a few letters) tells apart several sets of hosts of one process."""
        self.names = list(names)
        tag = f"chm{os.getpid()}{suffix}"  # interface names stay within 15 characters: chm4194304h0
        self.netns = {h: f"{tag}-{h}" for h in self.names}
        self.switch = f"{tag}-sw"
        # A /24 of 10/8 picked by pid: unique enough across concurrent runs, and private anyway.
        net = os.getpid() % 60000
        self.subnet = f"10.{200 + net // 250 % 50}.{net % 250}"
        self.addr = {h: f"{self.subnet}.{i + 1}" for i, h in enumerate(self.names)}
        self.cidr = f"{self.subnet}.0/24"
        self.map_file = Path(workdir) / "netns-hosts.map"
        self.env = {"CHIMERA_NETNS_MAP": str(self.map_file)}

    # -- setup / teardown -------------------------------------------------------------------------
    def __enter__(self):
        sweep_stale()
        try:
            self._create()
        except BaseException:
            self.destroy()
            raise
        return self

    def __exit__(self, *exc):
        self.destroy()

    def _create(self):
        _ip("netns", "add", self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        hosts_file = "127.0.0.1 localhost\n" + "".join(f"{self.addr[h]} {h}\n" for h in self.names)
        for i, h in enumerate(self.names):
            ns = self.netns[h]
            _ip("netns", "add", ns)
            # Created in the machine's namespace (no address there) and moved out at once.
            veth, port = self._veth_names(i)
            _ip("link", "add", veth, "type", "veth", "peer", "name", port)
            _ip("link", "set", veth, "netns", ns)
            _ip("link", "set", port, "netns", self.switch)
            _ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
            _ip("-n", ns, "link", "set", veth, "name", "eth0")
            _ip("-n", ns, "addr", "add", f"{self.addr[h]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            (ETC_NETNS / ns).mkdir(parents=True, exist_ok=True)
            (ETC_NETNS / ns / "hosts").write_text(hosts_file)
        self.map_file.write_text("".join(f"{h} {self.netns[h]}\n" for h in self.names))

    def _veth_names(self, i):
        # Pairs are made in the machine's namespace, so their names carry the tag too.
        return f"{self.switch[:-3]}h{i}", f"{self.switch[:-3]}p{i}"

    def destroy(self):
        """Kills every process left in the namespaces, then removes them (and their veths)."""
        for i in range(len(self.names)):  # a setup cut short may leave a pair in the machine's namespace
            _ip("link", "del", self._veth_names(i)[0], check=False)
        for ns in [*self.netns.values(), self.switch]:
            self.kill_all(ns)
            _remove_netns(ns)

    # -- processes ---------------------------------------------------------------------------------
    def pids(self, host_or_ns):
        ns = self.netns.get(host_or_ns, host_or_ns)
        p = _ip("netns", "pids", ns, check=False)
        return [int(x) for x in p.stdout.split()] if p.returncode == 0 else []

    def pids_of(self, host_or_ns, program):
        """Pids in that namespace running `program` (argv[0], as given or its base name)."""
        found = []
        for pid in self.pids(host_or_ns):
            try:
                argv0 = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            except OSError:
                continue
            if program in (argv0, Path(argv0).name):
                found.append(pid)
        return found

    def kill_all(self, host_or_ns, program=None, sig=signal.SIGKILL, wait_s=5):
        """Every process in that namespace (all of them ours: nothing else enters it), or those
        running `program`."""
        def victims():
            return self.pids(host_or_ns) if program is None else self.pids_of(host_or_ns, program)
        for pid in victims():
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.time() + wait_s
        while victims() and time.time() < deadline:
            time.sleep(0.05)

    def argv(self, host, command):
        """argv that runs `command` (a list, or one shell string) on `host`. A list is exec'd by the
        remote shell, so the pid of the started process is the command's (signals reach it)."""
        text = command if isinstance(command, str) else "exec " + shlex.join(map(str, command))
        return [str(ENTER_HOST), host, text]

    def run(self, host, command, env=None, **kw):
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        kw.setdefault("timeout", 120)
        return subprocess.run(self.argv(host, command), env={**os.environ, **self.env, **(env or {})}, **kw)

    def popen(self, host, command, env=None, **kw):
        return subprocess.Popen(self.argv(host, command), env={**os.environ, **self.env, **(env or {})}, **kw)

    def set_link(self, host, up):
        _ip("-n", self.netns[host], "link", "set", "eth0", "up" if up else "down")

    def sysctl(self, host, key, value):
        ns = self.netns[host]
        p = subprocess.run(["ip", "netns", "exec", ns, "sysctl", "-q", "-w", f"{key}={value}"],
                           capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"sysctl {key}={value} in {ns}: {p.stderr.strip()}")

    def http_get(self, host, url, timeout=5):
        """GET url from `host` (its network is not this process's)."""
        code = ("import sys, urllib.request; "
                "sys.stdout.write(urllib.request.urlopen(sys.argv[1], timeout=float(sys.argv[2])).read().decode())")
        p = self.run(host, ["python3", "-c", code, url, timeout], timeout=timeout + 10)
        if p.returncode != 0:
            raise OSError(f"GET {url} from {host}: {p.stderr.strip().splitlines()[-1:] or p.returncode}")
        return p.stdout
