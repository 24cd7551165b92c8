//! Sleeping until a node's readers have something: one poll over its subscriptions and
//! servers, so that a node's loop wakes when a sample or a request arrives, not on a timer that
//! wakes it a thousand times a second to find nothing.
//!
//! A reader notifies once its sample is in the cache, and each `take` clears the notifications
//! before it reads, so a sample that comes while the loop is busy wakes the next wait.
//! The waits still end at a timeout the loop chooses, for its stop flag.

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token, event::Source};
use std::time::Duration;

/// The longest a node's loop sleeps with nothing to do: it looks at its stop flag in between.
pub const IDLE: Duration = Duration::from_millis(50);

pub struct Wake {
    poll: Poll,
    events: Events,
    readers: usize,
    /// Whether something may have arrived since the last [`Wake::arrived`].
    pending: bool,
}

impl Wake {
    pub fn new() -> std::io::Result<Self> {
        Ok(Wake {
            poll: Poll::new()?,
            events: Events::with_capacity(16),
            readers: 0,
            // What came before the first wait is served at once.
            pending: true,
        })
    }

    /// Wakes the waits when `reader` (a subscription, or a service's or an action's server)
    /// has something.
    pub fn watch(&mut self, reader: &mut impl Source) -> std::io::Result<()> {
        self.poll
            .registry()
            .register(reader, Token(self.readers), Interest::READABLE)?;
        self.readers += 1;
        Ok(())
    }

    /// Sleeps until something arrives or `timeout` passes.
    pub fn wait(&mut self, timeout: Duration) {
        match self.poll.poll(&mut self.events, Some(timeout)) {
            Ok(()) => self.pending |= !self.events.is_empty(),
            // Interrupted (EINTR): look at the readers rather than miss what woke it.
            Err(_) => self.pending = true,
        }
    }

    /// Whether something arrived since the last call, without sleeping.
    pub fn arrived(&mut self) -> bool {
        if !self.pending {
            self.wait(Duration::ZERO);
        }
        std::mem::take(&mut self.pending)
    }
}
