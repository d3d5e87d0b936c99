#!/usr/bin/env bash
# Install rl-supervisor on a Debian / Raspberry Pi OS companion computer.
#
#   sudo deploy/install.sh [--dry-run] [--serial /dev/ttyAMA0] [--baud 921600]
#
# What it does: a system user `rl-supervisor` (in group dialout), a venv in /opt/rl-supervisor/venv with this
# checkout installed, /etc/rl-supervisor/config.yaml (from deploy/config.example.yaml, kept if present), the
# systemd unit, and an example mavlink-router config that shares the autopilot's serial port between the
# daemon (UDP 127.0.0.1:14550) and a ground station (TCP port 5760 on the companion).
# --dry-run prints every command instead of running it.
set -euo pipefail

SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DRY_RUN=0
SERIAL=/dev/ttyAMA0
BAUD=921600
while [ $# -gt 0 ]; do
    case "$1" in
        --dry-run) DRY_RUN=1 ;;
        --serial|--baud)
            [ $# -ge 2 ] || { echo "install.sh: $1 needs a value (see --help)" >&2; exit 2; }
            if [ "$1" = --serial ]; then SERIAL="$2"; else BAUD="$2"; fi
            shift ;;
        -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

run() {
    if [ "$DRY_RUN" = 1 ]; then echo "+ $*"; else "$@"; fi
}

write_file() {  # write_file PATH MODE OWNER < content ; never overwrites an existing file
    local path="$1" mode="$2" owner="$3" content
    content="$(cat)"
    if [ -e "$path" ]; then
        echo "keeping existing $path"
        return
    fi
    if [ "$DRY_RUN" = 1 ]; then
        echo "+ write $path (mode $mode, owner $owner):"
        printf '%s\n' "$content" | sed 's/^/    /'
    else
        install -D -m "$mode" -o "${owner%%:*}" -g "${owner##*:}" /dev/null "$path"
        printf '%s\n' "$content" > "$path"
    fi
}

if [ "$DRY_RUN" = 0 ] && [ "$(id -u)" != 0 ]; then
    echo "install.sh: run as root (sudo), or with --dry-run to see what it would do" >&2
    exit 1
fi

run apt-get update
run apt-get install -y python3 python3-venv python3-dev
if ! id rl-supervisor >/dev/null 2>&1; then
    run useradd --system --home-dir /var/lib/rl-supervisor --no-create-home --shell /usr/sbin/nologin \
        --groups dialout rl-supervisor
fi
run python3 -m venv /opt/rl-supervisor/venv
run /opt/rl-supervisor/venv/bin/pip install --upgrade pip
run /opt/rl-supervisor/venv/bin/pip install "$SRC"
# the operator's commands on PATH, and the shipped policies where the example config points
run ln -sf /opt/rl-supervisor/venv/bin/supervisor /usr/local/bin/supervisor
run ln -sf /opt/rl-supervisor/venv/bin/mission /usr/local/bin/mission
run install -d -m 0755 /usr/share/rl-supervisor/policies
run install -m 0644 "$SRC"/supervisor/policies/*.npz /usr/share/rl-supervisor/policies/
# the invoking operator may talk to the daemon (control socket 0660, flight logs 0640: group rl-supervisor)
if [ -n "${SUDO_USER:-}" ] && [ "${SUDO_USER}" != root ]; then
    run usermod -aG rl-supervisor "$SUDO_USER"
    echo "note: $SUDO_USER joined group rl-supervisor; log in again for \`supervisor status\` to reach the daemon"
fi
run install -d -m 0750 -o root -g rl-supervisor /etc/rl-supervisor
write_file /etc/rl-supervisor/config.yaml 0640 root:rl-supervisor < "$SRC/deploy/config.example.yaml"
run install -m 0644 "$SRC/deploy/rl-supervisor.service" /etc/systemd/system/rl-supervisor.service

# mavlink-router shares the autopilot's serial port: the daemon on UDP 127.0.0.1:14550, a GCS on TCP 5760.
if ! command -v mavlink-routerd >/dev/null 2>&1; then
    echo "note: mavlink-routerd not found; build it from https://github.com/mavlink-router/mavlink-router"
    echo "      (meson setup build . && ninja -C build install), then: systemctl enable --now mavlink-router"
fi
write_file /etc/mavlink-router/main.conf 0644 root:root <<CONF
# mavlink-router: one serial link to the autopilot, shared by the supervisor and a ground station.
[General]
# a GCS connects with tcp:<companion host>:5760
TcpServerPort = 5760
ReportStats = false

[UartEndpoint autopilot]
Device = ${SERIAL}
Baud = ${BAUD}

[UdpEndpoint supervisor]
# the daemon's link.url is udpout:127.0.0.1:14550
Mode = Server
Address = 127.0.0.1
Port = 14550
CONF

run systemctl daemon-reload
if systemctl is-active --quiet rl-supervisor.service 2>/dev/null; then
    # never restarted from here: it may be flying. The old process would import the new code lazily.
    echo "note: rl-supervisor is running the previous version; on the ground: sudo systemctl restart rl-supervisor"
fi
run systemctl enable --now rl-supervisor.service
echo "installed. status: supervisor status --config /etc/rl-supervisor/config.yaml; logs: journalctl -u rl-supervisor -f"
