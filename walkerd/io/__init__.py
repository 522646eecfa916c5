"""The only code that touches the world: the CAN port (:mod:`.bus`, with its ``Port``
protocol) and raw-frame decoding (:mod:`.frames`), clocks (:mod:`.clock`), sd_notify
(:mod:`.sdnotify`), the control socket (:mod:`.control_socket`), the tick recorder
(:mod:`.recorder`, plain records), log set-up (:mod:`.logsetup`) and atomic file output
(:mod:`.atomic`)."""
