//! A watcher of a live run (`hmas echo`, `hmas hz`): what the recorder sees, every tick's state
//! with the controls that made it and the events, read from the plant's `tap`
//! ([`names::TAP`](crate::services::names::TAP)) rather than from `record`. The tap overwrites
//! what a watcher has not read and the watcher polls with short sleeps instead of asking to be
//! woken, so a watcher never slows the run and takes no CPU the run would notice; a watcher
//! that falls behind sees a gap in the ticks. It joins no barrier (the run does not wait for
//! it, nor count it).

use crate::link::{drain, napping, unpack};
use crate::services::{Bus, EventsSubscriber, RecordSubscriber};
use crate::BusError;
use hmas_model::Vec3;
use hmas_runtime::msg::{Control, EventFrame};
use hmas_runtime::ports::{ObserverPorts, StateView};
use hmas_runtime::LinkError;
use std::time::Duration;

/// How long a watcher sleeps between looks at the tap.
pub const LOOK: Duration = Duration::from_micros(200);

/// A watcher's ports: [`ObserverPorts`] on the tap and `events`.
pub struct WatchLink {
    records: RecordSubscriber,
    events: EventsSubscriber,
    x: Vec<Vec3>,
    controls: Vec<Control>,
    bus: Bus,
}

impl WatchLink {
    /// Opens a watcher's ports on `bus` (whose waiting should block: the watcher sleeps).
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        let n = bus.limits().agents;
        Ok(Self {
            records: bus.tap_subscriber()?,
            events: bus.events_subscriber()?,
            x: Vec::with_capacity(n),
            controls: Vec::with_capacity(n),
            bus,
        })
    }
}

/// A watcher's ports outlive the run as often as not (the run ends, its files are removed,
/// then the watcher lets go): iceoryx2 would warn of every file already gone, so the release
/// is quiet.
impl Drop for WatchLink {
    fn drop(&mut self) {
        iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    }
}

impl ObserverPorts for WatchLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let (records, w) = (&self.records, self.bus.waiting());
        let received = |e| LinkError::from(BusError::ice("receive tap", e));
        let sample = napping(w, LOOK, "state", || records.receive().map_err(received))?;
        let header = *sample.user_header().get();
        unpack(sample.payload(), &mut self.x, &mut self.controls);
        drop(sample);
        Ok(f((&header, &self.x)))
    }

    fn drain(
        &mut self,
        control: impl FnMut(&Control),
        event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        drain(&mut self.controls, &self.events, control, event)
    }
}
