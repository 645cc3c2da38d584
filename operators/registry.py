"""Registry names of the haptic operators (loaded lazily by the engine).

The engine reads :data:`OPERATORS` through the ``streamosr.operators`` entry
point; values are ``module:Class`` paths so nothing is imported until used.
"""

OPERATORS: dict[str, str] = {
    # name: "module:Class"  (one line per operator; keep sorted by area)
    "sensor-decoder": "streamosr_haptics.operators.sensor:SensorDecoder",
    "ros2-haptics": "streamosr_haptics.operators.ros2_haptics:Ros2Haptics",
    "trial-finder": "streamosr_haptics.operators.trial_finder:TrialFinder",
    "tap-estimator": "streamosr_haptics.operators.estimators.operators:TapEstimatorOp",
    "indent-estimator": "streamosr_haptics.operators.estimators.operators:IndentEstimatorOp",
    "slide-estimator": "streamosr_haptics.operators.estimators.operators:SlideEstimatorOp",
    "steady-state": "streamosr_haptics.operators.estimators.operators:SteadyStateOp",
    "open-set-split": "streamosr_haptics.operators.recognition.split_op:SplitOperator",
    "novelty-gate": "streamosr_haptics.operators.recognition.gate_op:GateOperator",
    "nb-classifier": "streamosr_haptics.operators.recognition.decide_ops:ClassifierOperator",
    "online-clusterer": "streamosr_haptics.operators.recognition.decide_ops:ClustererOperator",
    "recognition-monitor": "streamosr_haptics.operators.recognition.monitor_op:MonitorOperator",
    "open-set-recogniser": "streamosr_haptics.operators.recognition.recogniser_op:RecogniserOperator",
}
