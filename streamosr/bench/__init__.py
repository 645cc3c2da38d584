"""Benchmarks and host tuning: ``streamosr bench`` and what it needs, apart from the product.

The engine benchmark (:mod:`.engine`), the text a benchmark result prints as (:mod:`.report`),
the machine's CPU accounting beside the figures (:mod:`.machine`), and the host settings a
benchmark may give what it launches: a nice value (:mod:`.priority`) and a CPU wake-up latency
request (:mod:`.cpu_latency`), applied by :mod:`.host`. The everyday commands (``run``,
``estimate``, ``replay``, ``live``, ``recogniser-service``, ``router`` ...) never import this
package; a deployed worker gets its host settings from the host (systemd ``Nice=``, a tuned
profile: docs/howto/deploy-workers.md).
"""
