"""Registry names of the haptic operators (loaded lazily by the engine).

The engine reads :data:`OPERATORS` through the ``streamosr.operators`` entry
point; values are ``module:Class`` paths so nothing is imported until used.
"""

OPERATORS: dict[str, str] = {
    # name: "module:Class"  (one line per operator; keep sorted by area)
    "sensor-decoder": "streamosr_haptics.operators.sensor:SensorDecoderOperator",
    "ros2-haptics": "streamosr_haptics.operators.ros2_haptics:Ros2HapticsOperator",
    "table-haptics": "streamosr_haptics.operators.table_haptics:TableHapticsOperator",
    "trial-finder": "streamosr_haptics.operators.trial_finder:TrialFinderOperator",
    "wrench-offset": "streamosr_haptics.operators.wrench_offset:WrenchOffsetOperator",
    "tap-estimator": "streamosr_haptics.operators.estimators.operators:TapEstimatorOperator",
    "indent-estimator": "streamosr_haptics.operators.estimators.operators:IndentEstimatorOperator",
    "slide-estimator": "streamosr_haptics.operators.estimators.operators:SlideEstimatorOperator",
    "steady-state": "streamosr_haptics.operators.estimators.operators:SteadyStateOperator",
    "open-set-split": "streamosr_haptics.operators.recognition.split_op:OpenSetSplitOperator",
    "novelty-gate": "streamosr_haptics.operators.recognition.gate_op:NoveltyGateOperator",
    "nb-classifier": "streamosr_haptics.operators.recognition.decide_ops:NBClassifierOperator",
    "online-clusterer": "streamosr_haptics.operators.recognition.decide_ops:OnlineClustererOperator",
    "recognition-monitor": "streamosr_haptics.operators.recognition.monitor_op:RecognitionMonitorOperator",
    "open-set-recogniser": "streamosr_haptics.operators.recognition.recogniser_op:OpenSetRecogniserOperator",
}
