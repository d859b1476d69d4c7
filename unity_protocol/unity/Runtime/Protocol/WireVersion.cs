using System.Globalization;

namespace Bcssn.Sim.Protocol
{
    /// <summary>
    /// Semantic version of the wire contract (unity_protocol/version.py). A peer with another MAJOR
    /// version is refused; MINOR and PATCH differences are accepted (minor versions only add optional fields,
    /// which this package ignores when it reads them). 1.1 added the error code world_exists, optional fields
    /// this package does not send (instance_id, ErrorMessage key and episode_id) and server-scoped keys it
    /// does not use (it talks to the router's server on the 1.0 keys). 1.2 added the optional MapMessage fields
    /// map_hash and same_map_as (map reuse between episodes), which this package does not send: it sends the
    /// whole map every episode, as before.
    /// </summary>
    public static class WireVersion
    {
        /// <summary>The version this package speaks.</summary>
        public const string Current = "1.3.0";

        /// <summary>The major version, as it appears in the key prefix "bcssn/v1".</summary>
        public static int CurrentMajor { get { return Parse(Current)[0]; } }

        /// <summary>Splits MAJOR.MINOR.PATCH into three integers.</summary>
        /// <exception cref="VersionMismatchException">The text is not MAJOR.MINOR.PATCH.</exception>
        public static int[] Parse(string version)
        {
            string[] parts = (version ?? "").Split('.');
            var numbers = new int[3];
            bool valid = parts.Length == 3;
            for (int i = 0; valid && i < 3; i++)
                valid = parts[i].Length > 0 && IsDigits(parts[i]) && int.TryParse(parts[i], NumberStyles.None, CultureInfo.InvariantCulture, out numbers[i]);
            if (!valid)
                throw new VersionMismatchException(version, Current, "protocol_version '" + version + "' is not MAJOR.MINOR.PATCH");
            return numbers;
        }

        /// <summary>Throws when <paramref name="theirs"/> has another major version than <paramref name="ours"/>.</summary>
        /// <exception cref="VersionMismatchException">Major versions differ, or a version is malformed.</exception>
        public static void CheckCompatible(string theirs, string ours = Current)
        {
            if (Parse(theirs)[0] != Parse(ours)[0])
                throw new VersionMismatchException(theirs, ours, "protocol major version " + theirs + " is not compatible with " + ours);
        }

        private static bool IsDigits(string text)
        {
            foreach (char c in text)
                if (c < '0' || c > '9') return false;
            return true;
        }
    }
}
