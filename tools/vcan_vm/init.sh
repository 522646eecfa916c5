#!/bin/busybox sh
# PID 1 of the vcan-vm guest (copied into the initramfs as /init by tools/vcan_vm).
#
# Loads the kernel modules listed in /vcan-vm.conf, mounts the host's root (9p, read-only;
# or an overlay of it over a tmpfs with --overlay), a tmpfs on /tmp, /run and /var/tmp, the
# writable scratch folder (9p) at its host path, creates the vcan links, then runs
# $SCRATCH/.vcan-vm/cmd.sh chrooted into the host's root. The command's output goes to the
# console between two marker lines; its exit status goes to the last marker line and to
# $SCRATCH/.vcan-vm/rc. Then the guest powers off.
#
# /vcan-vm.conf sets: MODULES (load order), SCRATCH (host path), VCANS, ROOT_MODE (ro or
# overlay), KEEP (a host folder below /tmp, /var/tmp or /run to bind back in, or empty).

/bin/busybox mkdir -p /bin /sbin /usr/bin /usr/sbin /proc /sys /dev /host /lower /rw
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev 2>/dev/null
echo 1 >/proc/sys/kernel/printk   # kernel messages off the console from here on

. /vcan-vm.conf

fail() {
    echo "vcan-vm (guest): $*"
    echo "@@vcan-vm:rc=125@@"
    poweroff -f
}

for m in $MODULES; do
    insmod "/modules/$m.ko" || fail "cannot load kernel module $m"
done

P9="trans=virtio,version=9p2000.L,msize=512000"
if [ "$ROOT_MODE" = overlay ]; then
    # A writable, throwaway copy of the host's root: the host's files below, a tmpfs above.
    mount -t 9p -o "$P9,ro,cache=loose" hostroot /lower || fail "cannot mount the host's root (9p)"
    mount -t tmpfs -o mode=0755 rw /rw
    mkdir -p /rw/upper /rw/work
    mount -t overlay overlay -o lowerdir=/lower,upperdir=/rw/upper,workdir=/rw/work /host \
        || fail "cannot mount the overlay root"
else
    mount -t 9p -o "$P9,ro,cache=loose" hostroot /host || fail "cannot mount the host's root (9p)"
fi

R=/host
mount -t proc proc "$R/proc"
mount -t sysfs sysfs "$R/sys"
mount -t devtmpfs devtmpfs "$R/dev"
mkdir -p "$R/dev/pts" "$R/dev/shm" 2>/dev/null
mount -t devpts devpts "$R/dev/pts"
mount -t tmpfs -o mode=1777 shm "$R/dev/shm"
if [ -n "$KEEP" ]; then
    mkdir -p /hostview
    mount --bind "$R" /hostview || fail "cannot keep a view of the host's root"
fi
for d in /tmp /var/tmp; do
    mount -t tmpfs -o mode=1777 tmp "$R$d"
done
mount -t tmpfs -o mode=0755 run "$R/run"
if [ -n "$KEEP" ]; then
    mkdir -p "$R$KEEP"
    mount --bind "/hostview$KEEP" "$R$KEEP" || fail "cannot bind $KEEP into the guest"
fi
mkdir -p "$R$SCRATCH" 2>/dev/null
mount -t 9p -o "$P9" scratch "$R$SCRATCH" || fail "cannot mount the scratch folder (9p)"
hostname vcan-vm

# The host's ip (iproute2) knows every link type; busybox's is the fallback.
IP="chroot $R ip"
[ -x "$R/sbin/ip" ] || [ -x "$R/usr/sbin/ip" ] || [ -x "$R/bin/ip" ] || IP=ip
$IP link set lo up
for v in $VCANS; do
    $IP link add dev "$v" type vcan || fail "cannot create $v"
    $IP link set up "$v" || fail "cannot bring $v up"
done

echo "@@vcan-vm:begin@@"
chroot "$R" /usr/bin/env -i /bin/sh "$SCRATCH/.vcan-vm/cmd.sh" </dev/null
rc=$?
echo "$rc" >"$R$SCRATCH/.vcan-vm/rc"
sync
echo "@@vcan-vm:rc=$rc@@"
poweroff -f
