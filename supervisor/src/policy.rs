//! `--on-fault`: what the supervisor does when a process of the run stops making progress or
//! dies, per role. A policy is the user's word on a fault, so it parses from one short string
//! (`hold,agent=restart`) and says itself back the same way.

/// A text that is no [`FaultPolicies`], with what would be valid.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ParsePolicyError(String);

/// What the supervisor does about a fault of one process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultPolicy {
    /// Stop the run: finish the recording, exit non-zero naming the process.
    Stop,
    /// Wait for a silent process, saying so; the run goes on when it does.
    Hold,
    /// Start the process again (agents in real time); it rejoins at the current state.
    Restart,
}

impl FaultPolicy {
    /// Every policy.
    const ALL: [Self; 3] = [Self::Stop, Self::Hold, Self::Restart];

    /// Its name on the command line.
    fn name(self) -> &'static str {
        match self {
            Self::Stop => "stop",
            Self::Hold => "hold",
            Self::Restart => "restart",
        }
    }

    fn parse(s: &str) -> Result<Self, ParsePolicyError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                ParsePolicyError(format!(
                    "unknown policy `{s}`: expected stop, hold or restart"
                ))
            })
    }
}

/// The roles a policy is given to.
const ROLES: [&str; 4] = ["plant", "coordinator", "recorder", "agent"];

/// `--on-fault`: a policy per role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultPolicies {
    /// Per role, in the order of [`ROLES`].
    by_role: [FaultPolicy; 4],
}

impl FaultPolicies {
    /// Every role stops the run.
    pub const STOP: Self = Self {
        by_role: [FaultPolicy::Stop; 4],
    };

    /// The policy for the process named `name` (`plant`, `agent-3`, `agents-0-3`, …).
    pub fn of(&self, name: &str) -> FaultPolicy {
        let role = match name.split('-').next().unwrap_or(name) {
            "agents" => "agent",
            role => role,
        };
        ROLES
            .iter()
            .position(|r| *r == role)
            .map_or(FaultPolicy::Stop, |i| self.by_role[i])
    }

    /// Whether any role restarts.
    pub fn restarts(&self) -> bool {
        self.by_role.contains(&FaultPolicy::Restart)
    }
}

impl std::str::FromStr for FaultPolicies {
    type Err = ParsePolicyError;

    /// `POLICY` (every role), `ROLE=POLICY`, or a comma-separated list of them, later items
    /// winning; `restart` alone is `agent=restart`.
    fn from_str(s: &str) -> Result<Self, ParsePolicyError> {
        let mut p = Self::STOP;
        for item in s.split(',').map(str::trim) {
            match item.split_once('=') {
                None if item == "restart" => p.by_role[3] = FaultPolicy::Restart,
                None => p.by_role = [FaultPolicy::parse(item)?; 4],
                Some((role, policy)) => {
                    let i = ROLES
                        .iter()
                        .position(|r| *r == role.trim())
                        .ok_or_else(|| {
                            ParsePolicyError(format!(
                                "unknown role `{role}` in `{item}`: expected {}",
                                ROLES.join(", ")
                            ))
                        })?;
                    let policy = FaultPolicy::parse(policy.trim())?;
                    if policy == FaultPolicy::Restart && i != 3 {
                        return Err(ParsePolicyError(format!(
                            "`{item}`: only agents restart (a new {role} would not have the \
                             run's state)"
                        )));
                    }
                    p.by_role[i] = policy;
                }
            }
        }
        Ok(p)
    }
}

impl std::fmt::Display for FaultPolicies {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let items: Vec<String> = ROLES
            .iter()
            .zip(self.by_role)
            .map(|(r, p)| format!("{r}={}", p.name()))
            .collect();
        f.write_str(&items.join(","))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policies_parse_per_role() {
        let p: FaultPolicies = "hold,agent=restart".parse().unwrap();
        assert_eq!(p.of("plant"), FaultPolicy::Hold);
        assert_eq!(p.of("recorder"), FaultPolicy::Hold);
        assert_eq!(p.of("agent-3"), FaultPolicy::Restart);
        assert_eq!(p.of("agents-0-3"), FaultPolicy::Restart);
        let bare: FaultPolicies = "restart".parse().unwrap();
        assert_eq!(bare.of("coordinator"), FaultPolicy::Stop);
        assert_eq!(bare.of("agent-0"), FaultPolicy::Restart);
        assert_eq!(
            bare.to_string(),
            "plant=stop,coordinator=stop,recorder=stop,agent=restart"
        );
        let later: FaultPolicies = "recorder=hold,stop".parse().unwrap();
        assert_eq!(later, FaultPolicies::STOP);
        for bad in ["coordinator=restart", "pause", "robot=hold", "agent="] {
            assert!(bad.parse::<FaultPolicies>().is_err(), "{bad}");
        }
    }
}
