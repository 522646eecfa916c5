"""The only code that touches the world: the CAN port (:mod:`.bus`, with its ``Port``
protocol) and raw-frame decoding (:mod:`.frames`), clocks (:mod:`.clock`), sd_notify
(:mod:`.sdnotify`), the control socket (:mod:`.control_socket`), the tick recorder
(:mod:`.recorder`, plain records), log set-up (:mod:`.logsetup`), atomic file output
(:mod:`.atomic`), the one way a file named by a user is read (:mod:`.files`: regular files
only, bounded in size and nesting) and the commands' stop signals (:mod:`.interrupts`)."""
