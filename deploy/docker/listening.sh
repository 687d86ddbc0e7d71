#!/bin/sh
# listening PORT [udp]: exit 0 when a TCP socket listens on PORT in this container (with
# udp: a UDP socket is bound to it, as the QUIC router's is). The health check of the router
# and the emulators: it reads /proc/net/{tcp,udp}{,6} instead of connecting, so a probe
# never takes the profiler emulator's single sensor connection nor starts the robot
# emulator's job (its command port starts the print).
port=$(printf '%04X' "${1:?usage: listening PORT [udp]}")
# Column 2 is local address:port in hex, column 4 the state (0A = LISTEN, 07 = a bound UDP socket).
if [ "${2:-tcp}" = udp ]; then
    files="/proc/net/udp /proc/net/udp6" state=07
else
    files="/proc/net/tcp /proc/net/tcp6" state=0A
fi
# shellcheck disable=SC2086 # two file names
awk -v p=":$port" -v s="$state" 'NR > 1 && substr($2, length($2) - 4) == p && $4 == s { found = 1 }
    END { exit !found }' $files 2>/dev/null
