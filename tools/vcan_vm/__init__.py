"""vcan-vm: run one command in a throwaway QEMU guest that has real SocketCAN (vcan).

For hosts whose kernel has no CAN (no AF_CAN, no vcan). The guest boots Debian's own
kernel package (its can, can-raw, vcan modules) with a static busybox as init, sees the
host's root read-only over 9p (so the host's Python, venv and repository are there at the
same paths), gets a tmpfs on /tmp, /run and /var/tmp and a writable scratch folder (a second
9p export, at its host path), creates vcan0, runs the command chrooted into the host's root,
prints its output and exits with its exit status. Everything in the guest runs under TCG,
far slower than on the host: test behaviour there, not speed.

    python3 tools/vcan_vm run [options] -- COMMAND [ARG...]   run COMMAND in the guest
    python3 tools/vcan_vm fetch                               download and cache the kernel
    python3 tools/vcan_vm check                               report each piece, exit 1 if
                                                              one is missing

(Only the standard library: any Python 3.11, the venv's or the system's. With tools/ on the
path, ``python3 -m vcan_vm`` is the same.)

Pieces (Debian 12): qemu-system-x86 and busybox-static from apt, the kernel from
``apt-get download linux-image-<version>-amd64`` (the version linux-image-amd64 depends on),
cached in ``~/.cache/walkerd-vcan-vm`` (``$WALKERD_VCAN_VM_CACHE``). A missing piece stops
the tool with one line that names it. Exit status: the command's; 124 on timeout; 125 when
the tool or the guest fails before the command finishes.

Inside the guest: ``WALKERD_SOCKETCAN=1``, ``VCAN_VM_SCRATCH`` (the scratch folder),
``HOME=/tmp``; the command runs as root, in --cwd (default: the current folder), stdin
empty, stdout and stderr both on the console.

Modules: ``kernel`` (the cached kernel package and the module load order), ``initramfs``
(busybox, the modules and ``init.sh`` as a newc cpio), ``guest`` (booting QEMU and relaying
the command's output and status), ``cli`` (the command line), ``failure`` (its name, usage
line, and how it stops).
"""
