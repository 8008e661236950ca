# A small graph for bringup's tests (tests/bringup/test_supervisor.py): an "actuator" that
# publishes, a "controller" and a non-critical "recorder" that listen. Started in that order;
# stopped controller, actuator, recorder (the documented role order, not reverse start order).
profile: bringup_test
use_sim_time: false
shutdown_timeout: 20.0
exit_when: {node: controller, exits: true}   # when exit_after messages were heard
nodes:
  - name: hand
    module: tests.bringup.graph_node
    role: actuator
    env: {BRINGUP_TEST_NODE: hand}
    parameters:
      publish: /bringup_test/state
      rate: 20.0
      stop_file: ${run_dir}/stops.txt
      label: hand of ${profile}
  - name: controller
    module: tests.bringup.graph_node
    role: controller
    env: {BRINGUP_TEST_NODE: controller}
    parameters:
      subscribe: /bringup_test/state
      exit_after: 0            # 0: never; --set controller.exit_after=N ends the graph
      stop_file: ${run_dir}/stops.txt
  - name: recorder
    module: tests.bringup.graph_node
    role: recorder
    critical: false
    env: {BRINGUP_TEST_NODE: recorder}
    parameters:
      subscribe: /bringup_test/state
      stop_file: ${run_dir}/stops.txt
