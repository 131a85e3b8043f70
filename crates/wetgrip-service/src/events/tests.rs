use super::*;
use std::time::Instant;

#[tokio::test]
async fn a_change_wakes_its_follower_at_once_and_others_wait_it_out() {
    let events = JobEvents::default();
    let mut watch = events.subscribe();
    events.changed("other");
    events.changed("job");
    let t = Instant::now();
    watch.changed("job", Duration::from_secs(10)).await;
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    // Nothing more for "job": the wait ends at its bound, not before.
    let t = Instant::now();
    watch.changed("job", Duration::from_millis(200)).await;
    assert!(
        t.elapsed() >= Duration::from_millis(200),
        "{:?}",
        t.elapsed()
    );
}
