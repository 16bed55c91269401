//! Who sent a control: on iceoryx2 every sample names the publisher it came from, and every
//! publisher the node it belongs to, whose name is its process's (`agent-3`, `agents-0-3`).
//! The plant checks each control's agent against the agents its sender's process hosts, so
//! that a process that sends another agent's control (an agent from outside that got its
//! index wrong) is named, rather than taken for that agent (docs/protocol.md, "What the plant
//! refuses"). A sender is looked up once, on its first sample.

use crate::frames::ControlWire;
use crate::services::{PortFactory, Service};
use core::ops::Range;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::service::port_factory::PortFactory as _;

/// The agents each publisher of `control` may send, as far as its node's name says.
pub(crate) struct Senders {
    service: PortFactory<[ControlWire]>,
    config: iceoryx2::config::Config,
    /// Per publisher seen: the agents its process hosts (`None`: a process that hosts no
    /// agents by name, such as a replay's harness, whose controls are not checked).
    known: Vec<(UniquePublisherId, Option<Range<usize>>)>,
}

impl Senders {
    /// The senders of `service`, looked up in the nodes of `config`.
    pub(crate) fn new(
        service: PortFactory<[ControlWire]>,
        config: iceoryx2::config::Config,
    ) -> Self {
        Self {
            service,
            config,
            known: Vec::new(),
        }
    }

    /// The agents publisher `id` may send controls for (`None`: any).
    pub(crate) fn hosts(&mut self, id: UniquePublisherId) -> Option<Range<usize>> {
        if let Some((_, hosts)) = self.known.iter().find(|(p, _)| *p == id) {
            return hosts.clone();
        }
        let hosts = self.look_up(id);
        self.known.push((id, hosts.clone()));
        hosts
    }

    /// The agents the node of publisher `id` hosts, by its name.
    fn look_up(&self, id: UniquePublisherId) -> Option<Range<usize>> {
        let mut node = None;
        self.service.dynamic_config().list_publishers(|p| {
            if p.publisher_id == id {
                node = Some(p.node_id);
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        });
        let node = node?;
        let mut name = None;
        let _ = Node::<Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = &state {
                if *view.id() == node {
                    name = view.details().as_ref().map(|d| d.name().to_string());
                    return CallbackProgression::Stop;
                }
            }
            CallbackProgression::Continue
        });
        agents_of(&name?)
    }
}

/// The agents a process of this name hosts: `agent-3` agent index 3, `agents-0-3` indices 0
/// to 3; none for another name.
fn agents_of(name: &str) -> Option<Range<usize>> {
    let range = name
        .strip_prefix("agents-")
        .or_else(|| name.strip_prefix("agent-"))?;
    hmas_runtime::agent::parse_range(range).ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_process_name_says_which_agents_it_hosts() {
        assert_eq!(super::agents_of("agent-3"), Some(3..4));
        assert_eq!(super::agents_of("agents-0-3"), Some(0..4));
        assert_eq!(super::agents_of("hmas-rerun"), None);
        assert_eq!(super::agents_of("agent-x"), None);
    }
}
