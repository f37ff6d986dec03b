//! Tests of the scheduler scripts' pieces: Slurm's times, shell quoting, Kubernetes names.

use super::k8s::k8s_name;
use super::slurm::{sh, slurm_time};

#[test]
fn slurm_times_round_up_to_the_minute() {
    assert_eq!(slurm_time(1), "0-00:01:00");
    assert_eq!(slurm_time(60), "0-00:01:00");
    assert_eq!(slurm_time(61), "0-00:02:00");
    assert_eq!(slurm_time(25 * 3600 + 30), "1-01:01:00");
}

#[test]
fn shell_words_and_kubernetes_names() {
    assert_eq!(sh("a b"), "'a b'");
    assert_eq!(sh("it's"), "'it'\\''s'");
    assert_eq!(
        k8s_name("slimdog-sweep-Paper_1.2"),
        "slimdog-sweep-paper-1-2"
    );
}
